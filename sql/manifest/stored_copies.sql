-- stored_copies: for each of the given sha256 values, the first stored file of the manifest with
-- that content outside this run's own files: the earliest first seen (then batch id, file name).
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
    qualify row_number() over (partition by sha256 order by first_seen_at, batch_id, source_name) = 1
    order by sha256

)

select * from final
