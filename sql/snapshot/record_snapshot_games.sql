-- record_snapshot_games: a published snapshot's games into dim_snapshot_games, from the build's
-- temporary table. Parameters: {{ games_table }}, that table's name.
insert into dim_snapshot_games by name select * from {{ games_table }}
