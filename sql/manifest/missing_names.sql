-- missing_names: the file names of batch $1 that are not in the list $2 (a batch moved to a
-- directory that lacks them), by name.
with

batch as (

    select source_name
    from manifest
    where batch_id = $1

),

final as (

    select source_name
    from batch
    where not list_contains($2, source_name)
    order by source_name

)

select * from final
