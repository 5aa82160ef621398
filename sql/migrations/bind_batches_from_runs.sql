-- bind_batches_from_runs: a batch ingested before batch ids were bound (pipeline.warehouse.tables.BATCHES)
-- belongs to the directory of its latest run; batches bound already are left as they are.
insert into batches
with

runs as (

    select
        *,
        coalesce(started_at, timestamp '1970-01-01') as latest
    from ingest_runs
    where batch_dir is not null

),

unbound as (

    select *
    from runs
    where batch_id not in (select batch_id from batches)

),

final as (

    select
        batch_id,
        arg_max(batch_dir, latest) as batch_dir,
        min(started_at) as bound_at,
        arg_max(flow_run_id, latest) as flow_run_id
    from unbound
    group by batch_id

)

select * from final
