-- int_observation_cells: the observations of int_observations counted per (batch, game, object,
-- noisy pos_count, 1 m observer distance bin): samples and error sums (metres), so that the
-- analyses over a 1000-game lake answer in seconds. Built per game, incrementally: refresh
-- adds the games new to the lake and drops those that left it.
-- materialized: incremental
{% import "macros/objects.sql" as objects_of %}
with

observations as (

    -- the refresh renders constant game filters here (DuckDB then opens only those partitions)
    select * from int_observations
    where {{ games_filter }}

),

cells as (

    -- grouped by the integer slot: the object's names are made once per cell (final)
    select
        batch_id,
        game_id,
        slot,
        is_observer,
        is_unknown,
        n_pos_count,
        floor(distance)::smallint as distance_m,
        count(*) as samples,
        sum(error) as sum_error,
        sum((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as sum_error_sq
    from observations
    group by all

),

final as (

    select
        batch_id,
        game_id,
        {{ objects_of.slot_columns() }}
        is_observer,
        is_unknown,
        n_pos_count::smallint as pos_count,
        -- accurate observer distance, whole metres (floor)
        distance_m,
        samples::bigint as samples,
        sum_error,
        sum_error_sq
    from cells

)

select * from final
