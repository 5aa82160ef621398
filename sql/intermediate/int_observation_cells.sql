-- int_observation_cells: the observations of int_observations counted per (batch, game, object,
-- noisy pos_count, 1 m observer distance bin): samples and error sums (metres), so that the
-- analyses over a 1000-game lake answer in seconds. Built per game, incrementally: refresh
-- adds the games new to the lake and drops those that left it.
-- materialized: incremental
with

observations as (

    -- the refresh renders constant game filters here (DuckDB then opens only those partitions)
    select * from int_observations
    where {{ games_filter }}

),

final as (

    select
        batch_id,
        game_id,
        object,
        unum,
        object_class,
        team,
        is_observer,
        is_unknown,
        n_pos_count::smallint as pos_count,
        -- accurate observer distance, whole metres (floor)
        floor(distance)::smallint as distance_m,
        count(*)::bigint as samples,
        sum(error) as sum_error,
        sum((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as sum_error_sq
    from observations
    group by all

)

select * from final
