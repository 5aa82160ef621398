-- bound_dir: the directory batch $1 is bound to (no row: not bound yet).
with

final as (

    select batch_dir
    from batches
    where batch_id = $1

)

select * from final
