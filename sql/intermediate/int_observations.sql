-- int_observations: one row per (batch, game, cycle, object): the noisy estimate beside the
-- accurate position, the accurate distance to the observer (metres, band) and the noisy error.
-- Objects by slot: 0 ball, 1-11 teammates, 12-22 opponents (sql/macros/objects.sql).
{% import "macros/objects.sql" as objects_of %}
with

frames as (

    select * from stg_frames

),

games as (

    select batch_id, game_id, observer_unum from stg_games

),

observed as (

    -- one row per object: unnest zips the per-slot lists (twice as fast as unpivot here, and it
    -- needs no column-name parsing)
    select
        frames.batch_id,
        frames.game_id,
        frames.cycle,
        games.observer_unum,
        {{ objects_of.observer("x") }} as obs_x,
        {{ objects_of.observer("y") }} as obs_y,
        unnest(range({{ objects | length }})) as slot,
        unnest({{ objects_of.per_slot("n", "x") }}) as n_x,
        unnest({{ objects_of.per_slot("n", "y") }}) as n_y,
        unnest({{ objects_of.per_slot("n", "pos_count") }}) as n_pos_count,
        unnest({{ objects_of.per_slot("a", "x") }}) as a_x,
        unnest({{ objects_of.per_slot("a", "y") }}) as a_y
    from frames
    left join games using (batch_id, game_id)

),

measured as (

    select
        *,
        sqrt((a_x - obs_x) ** 2 + (a_y - obs_y) ** 2) as distance,
        sqrt((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as error
    from observed

),

final as (

    select
        batch_id,
        game_id,
        cycle,
        -- 0 ball, 1-11 teammates, 12-22 opponents (what summaries group by; the names follow)
        slot,
        {{ objects_of.slot_columns() }}
        coalesce(slot between 1 and {{ n_players }} and slot = observer_unum, false) as is_observer,
        n_x is null as is_unknown,
        n_x,
        n_y,
        n_pos_count,
        a_x,
        a_y,
        distance,
        -- observer distance bands (metres): 3 m is the sense-anything radius, 20 m and 40 m the
        -- distances beyond which a player may lose its number and then its team (FORMATS.md 6)
        case
            when distance < 3 then '0-3 m'
            when distance < 20 then '3-20 m'
            when distance < 40 then '20-40 m'
            when distance >= 40 then '40+ m'
        end as distance_band,
        error
    from measured

)

select * from final
