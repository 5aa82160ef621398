-- recorded_snapshot: what dim_snapshots records of one snapshot (no row: none recorded).
-- Parameters: $1 snapshot id.
with

recorded as (

    select n_games, created_at from dim_snapshots where snapshot_id = $1

),

final as (

    select * from recorded

)

select * from final
