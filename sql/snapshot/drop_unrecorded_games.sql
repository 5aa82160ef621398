-- drop_unrecorded_games: the dim_snapshot_games rows of snapshots dim_snapshots does not record
-- (a build killed before its snapshot was recorded; see unrecorded_snapshots).
delete from dim_snapshot_games
where snapshot_id not in (select snapshot_id from dim_snapshots)
