-- last_report: the report (JSON text) of the last finished ingest run, of batch $1 or (NULL)
-- of any batch (no row: none finished).
with

finished as (

    select
        report_json,
        finished_at
    from ingest_runs
    where finished_at is not null
        and ($1::varchar is null or batch_id = $1::varchar)

),

final as (

    select report_json
    from finished
    order by finished_at desc
    limit 1

)

select * from final
