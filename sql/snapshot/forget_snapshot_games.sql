-- forget_snapshot_games: the games recorded for one snapshot id, before they are recorded again
-- (publish). Parameters: $1 snapshot id.
delete from dim_snapshot_games where snapshot_id = $1
