-- rows: every column of the manifest's rows, of batch $1 or (NULL) of every batch, by batch
-- and file name.
with

final as (

    select *
    from manifest
    where $1::varchar is null
        or batch_id = $1::varchar
    order by batch_id, source_name

)

select * from final
