-- stored_copies: the stored files of the manifest with one of the given sha256 values, outside
-- this run's own files, the earliest first (pipeline.ingest.manifest.stored_copies keeps the first per sha256).
-- Parameters: $1 sha256 values, $2 stored statuses, $3 this run's batch id, $4 its file names.
with

stored as (

    select
        sha256,
        batch_id,
        source_name,
        first_seen_at
    from manifest
    where list_contains($1, sha256)
        and list_contains($2, status)
        and not (batch_id = $3 and list_contains($4, source_name))

),

final as (

    select
        sha256,
        batch_id,
        source_name
    from stored
    order by first_seen_at, batch_id, source_name

)

select * from final
