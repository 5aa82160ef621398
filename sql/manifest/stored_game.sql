-- stored_game: the stored files of game $1 (one per batch that holds it), by batch id.
-- Parameters: $1 game id, $2 stored statuses (pipeline.ingest.manifest.STORED_STATUSES).
with

stored as (

    select
        batch_id,
        source_name,
        mcap_path
    from manifest
    where game_id = $1
        and list_contains($2, status)

),

final as (

    select * from stored
    order by batch_id

)

select * from final
