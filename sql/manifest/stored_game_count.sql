-- stored_game_count: the distinct games stored in the warehouse, or (a list $2) in those batches.
-- Parameters: $1 stored statuses (pipeline.ingest.manifest.STORED_STATUSES), $2 batch ids or NULL.
with

stored as (

    select game_id
    from manifest
    where list_contains($1, status)
        and ($2::varchar[] is null or list_contains($2::varchar[], batch_id))

),

final as (

    select count(distinct game_id) as n from stored

)

select * from final
