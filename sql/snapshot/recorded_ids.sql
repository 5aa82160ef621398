-- recorded_ids: the ids of the snapshots dim_snapshots records, in order (fct_windows unions their files).
with

recorded as (

    select snapshot_id from dim_snapshots

),

final as (

    select snapshot_id from recorded order by snapshot_id

)

select * from final
