-- unfinished_runs: the ingest runs not marked finished (running, or killed), of batch $1 or
-- (NULL) of every batch, the earliest first.
with

final as (

    select
        batch_id,
        flow_run_id,
        started_at
    from ingest_runs
    where finished_at is null
        and ($1::varchar is null or batch_id = $1::varchar)
    order by started_at

)

select * from final
