-- stored_games: (game_id, batch_id) of every stored game of the manifest (of the batches $2; NULL:
-- every one), one per game id, taken from the first batch by id as sql/snapshot/games.sql takes
-- it, by game id: what the split of a snapshot's games is checked on before the build.
-- Parameters: $1 stored statuses (pipeline.ingest.manifest.STORED_STATUSES), $2 batch ids or NULL.
with

stored as (

    select distinct game_id, batch_id
    from manifest
    where list_contains($1, status)
        and ($2::varchar[] is null or list_contains($2::varchar[], batch_id))

),

final as (

    select game_id, batch_id
    from stored
    -- first batch wins
    qualify row_number() over (partition by game_id order by batch_id) = 1
    order by game_id

)

select * from final
