-- first_seen: when each of the files $2 of batch $1 was first seen (files the manifest lacks:
-- no row).
with

final as (

    select
        source_name,
        first_seen_at
    from manifest
    where batch_id = $1
        and list_contains($2, source_name)

)

select * from final
