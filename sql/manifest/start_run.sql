-- start_run: the row of an ingest run that starts (finished_at NULL until finish_run).
-- Parameters: $1 flow run id, $2 batch id, $3 batch directory, $4 when (UTC).
insert or replace into ingest_runs (flow_run_id, batch_id, batch_dir, started_at)
values ($1, $2, $3, $4)
