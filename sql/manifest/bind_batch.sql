-- bind_batch: bind a batch id to its directory, or move it (a batch id is one row).
-- Parameters: $1 batch id, $2 directory (absolute, resolved), $3 when (UTC), $4 flow run id.
insert or replace into batches (batch_id, batch_dir, bound_at, flow_run_id)
values ($1, $2, $3, $4)
