-- known_batches: every batch id the manifest knows, in order (a batch a snapshot names must be one).
with

batches as (

    select distinct batch_id from manifest

),

final as (

    select batch_id from batches order by batch_id

)

select * from final
