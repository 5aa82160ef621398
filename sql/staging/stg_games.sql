-- stg_games: one row per game in the lake, from the ingest manifest (pipeline/ingest/manifest.py):
-- the current row of each (batch, source file) whose partition was written.
with

manifest as (

    select * from manifest

),

final as (

    select
        batch_id::varchar as batch_id,
        game_id::varchar as game_id,
        source_name::varchar as source_name,
        sha256::varchar as sha256,
        layout::varchar as layout,
        rows::bigint as rows,
        cycle_min::integer as cycle_min,
        cycle_max::integer as cycle_max,
        observer_unum::tinyint as observer_unum,
        kickoff_time::timestamp as kickoff_time,
        server_port::integer as server_port,
        status::varchar as status,
        parquet_path::varchar as parquet_path,
        flow_run_id::varchar as flow_run_id,
        updated_at::timestamp as updated_at
    from manifest
    where status in ('ingested', 'unchanged', 'replaced', 'repaired', 'kept')  -- manifest.STORED_STATUSES
        and game_id is not null

)

select * from final
