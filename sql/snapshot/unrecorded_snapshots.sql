-- unrecorded_snapshots: snapshot ids with rows in dim_snapshot_games but none in dim_snapshots
-- (what builds killed before the games moved in with their snapshot left).
with

recorded as (

    select snapshot_id from dim_snapshots

),

final as (

    select distinct snapshot_id
    from dim_snapshot_games
    where snapshot_id not in (select snapshot_id from recorded)

)

select * from final
