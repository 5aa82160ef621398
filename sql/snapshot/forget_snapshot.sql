-- forget_snapshot: the record of one snapshot id, before it is recorded again (publish, in one
-- transaction with record_snapshot). Parameters: $1 snapshot id.
delete from dim_snapshots where snapshot_id = $1
