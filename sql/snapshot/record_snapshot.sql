-- record_snapshot: one published snapshot into dim_snapshots (pipeline.warehouse.tables.DIM_SNAPSHOTS).
-- Parameters: $1 id, $2 created at, $3 folder (relative to the warehouse root), $4 rows, $5 games,
-- $6 parameters (JSON).
insert into dim_snapshots values ($1, $2, $3, $4, $5, $6)
