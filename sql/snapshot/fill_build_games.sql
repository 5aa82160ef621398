-- fill_build_games: the games being built into the build's temporary table (the window mart
-- reads it), from the plan's table registered on the connection. Parameters: {{ games_table }},
-- the temporary table; {{ plan_games }}, the registered plan table.
insert into {{ games_table }} by name select * from {{ plan_games }}
