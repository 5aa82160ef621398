-- is_stored: the number of stored rows of one file of the manifest (0 or 1).
-- Parameters: $1 batch id, $2 file name, $3 stored statuses (pipeline.ingest.manifest.STORED_STATUSES).
with

stored as (

    select batch_id, source_name
    from manifest
    where batch_id = $1
        and source_name = $2
        and list_contains($3, status)

),

final as (

    select count(*) as n from stored

)

select * from final
