-- int_observations: one row per (batch, game, cycle, object): the noisy estimate beside the
-- accurate position, the accurate distance to the observer (metres, band) and the noisy error.
-- Generated from pipeline/schema.py by `python -m pipeline.warehouse generate`; do not edit.
with

frames as (

    select * from stg_frames

),

games as (

    select batch_id, game_id, observer_unum from stg_games

),

observed as (

    select
        frames.batch_id,
        frames.game_id,
        frames.cycle,
        games.observer_unum,
        case observer_unum when 1 then frames.a_tm1_x when 2 then frames.a_tm2_x when 3 then frames.a_tm3_x when 4 then frames.a_tm4_x when 5 then frames.a_tm5_x when 6 then frames.a_tm6_x when 7 then frames.a_tm7_x when 8 then frames.a_tm8_x when 9 then frames.a_tm9_x when 10 then frames.a_tm10_x when 11 then frames.a_tm11_x end as obs_x,
        case observer_unum when 1 then frames.a_tm1_y when 2 then frames.a_tm2_y when 3 then frames.a_tm3_y when 4 then frames.a_tm4_y when 5 then frames.a_tm5_y when 6 then frames.a_tm6_y when 7 then frames.a_tm7_y when 8 then frames.a_tm8_y when 9 then frames.a_tm9_y when 10 then frames.a_tm10_y when 11 then frames.a_tm11_y end as obs_y,
        frames.n_ball_x,
        frames.n_ball_y,
        frames.n_ball_pos_count,
        frames.a_ball_x,
        frames.a_ball_y,
        frames.n_tm1_x,
        frames.n_tm1_y,
        frames.n_tm1_pos_count,
        frames.a_tm1_x,
        frames.a_tm1_y,
        frames.n_tm2_x,
        frames.n_tm2_y,
        frames.n_tm2_pos_count,
        frames.a_tm2_x,
        frames.a_tm2_y,
        frames.n_tm3_x,
        frames.n_tm3_y,
        frames.n_tm3_pos_count,
        frames.a_tm3_x,
        frames.a_tm3_y,
        frames.n_tm4_x,
        frames.n_tm4_y,
        frames.n_tm4_pos_count,
        frames.a_tm4_x,
        frames.a_tm4_y,
        frames.n_tm5_x,
        frames.n_tm5_y,
        frames.n_tm5_pos_count,
        frames.a_tm5_x,
        frames.a_tm5_y,
        frames.n_tm6_x,
        frames.n_tm6_y,
        frames.n_tm6_pos_count,
        frames.a_tm6_x,
        frames.a_tm6_y,
        frames.n_tm7_x,
        frames.n_tm7_y,
        frames.n_tm7_pos_count,
        frames.a_tm7_x,
        frames.a_tm7_y,
        frames.n_tm8_x,
        frames.n_tm8_y,
        frames.n_tm8_pos_count,
        frames.a_tm8_x,
        frames.a_tm8_y,
        frames.n_tm9_x,
        frames.n_tm9_y,
        frames.n_tm9_pos_count,
        frames.a_tm9_x,
        frames.a_tm9_y,
        frames.n_tm10_x,
        frames.n_tm10_y,
        frames.n_tm10_pos_count,
        frames.a_tm10_x,
        frames.a_tm10_y,
        frames.n_tm11_x,
        frames.n_tm11_y,
        frames.n_tm11_pos_count,
        frames.a_tm11_x,
        frames.a_tm11_y,
        frames.n_opp1_x,
        frames.n_opp1_y,
        frames.n_opp1_pos_count,
        frames.a_opp1_x,
        frames.a_opp1_y,
        frames.n_opp2_x,
        frames.n_opp2_y,
        frames.n_opp2_pos_count,
        frames.a_opp2_x,
        frames.a_opp2_y,
        frames.n_opp3_x,
        frames.n_opp3_y,
        frames.n_opp3_pos_count,
        frames.a_opp3_x,
        frames.a_opp3_y,
        frames.n_opp4_x,
        frames.n_opp4_y,
        frames.n_opp4_pos_count,
        frames.a_opp4_x,
        frames.a_opp4_y,
        frames.n_opp5_x,
        frames.n_opp5_y,
        frames.n_opp5_pos_count,
        frames.a_opp5_x,
        frames.a_opp5_y,
        frames.n_opp6_x,
        frames.n_opp6_y,
        frames.n_opp6_pos_count,
        frames.a_opp6_x,
        frames.a_opp6_y,
        frames.n_opp7_x,
        frames.n_opp7_y,
        frames.n_opp7_pos_count,
        frames.a_opp7_x,
        frames.a_opp7_y,
        frames.n_opp8_x,
        frames.n_opp8_y,
        frames.n_opp8_pos_count,
        frames.a_opp8_x,
        frames.a_opp8_y,
        frames.n_opp9_x,
        frames.n_opp9_y,
        frames.n_opp9_pos_count,
        frames.a_opp9_x,
        frames.a_opp9_y,
        frames.n_opp10_x,
        frames.n_opp10_y,
        frames.n_opp10_pos_count,
        frames.a_opp10_x,
        frames.a_opp10_y,
        frames.n_opp11_x,
        frames.n_opp11_y,
        frames.n_opp11_pos_count,
        frames.a_opp11_x,
        frames.a_opp11_y
    from frames
    left join games using (batch_id, game_id)

),

unpivoted as (

    from observed unpivot include nulls (
        (n_x, n_y, n_pos_count, a_x, a_y) for slot in (
            (n_ball_x, n_ball_y, n_ball_pos_count, a_ball_x, a_ball_y) as "ball.0",
            (n_tm1_x, n_tm1_y, n_tm1_pos_count, a_tm1_x, a_tm1_y) as "tm.1",
            (n_tm2_x, n_tm2_y, n_tm2_pos_count, a_tm2_x, a_tm2_y) as "tm.2",
            (n_tm3_x, n_tm3_y, n_tm3_pos_count, a_tm3_x, a_tm3_y) as "tm.3",
            (n_tm4_x, n_tm4_y, n_tm4_pos_count, a_tm4_x, a_tm4_y) as "tm.4",
            (n_tm5_x, n_tm5_y, n_tm5_pos_count, a_tm5_x, a_tm5_y) as "tm.5",
            (n_tm6_x, n_tm6_y, n_tm6_pos_count, a_tm6_x, a_tm6_y) as "tm.6",
            (n_tm7_x, n_tm7_y, n_tm7_pos_count, a_tm7_x, a_tm7_y) as "tm.7",
            (n_tm8_x, n_tm8_y, n_tm8_pos_count, a_tm8_x, a_tm8_y) as "tm.8",
            (n_tm9_x, n_tm9_y, n_tm9_pos_count, a_tm9_x, a_tm9_y) as "tm.9",
            (n_tm10_x, n_tm10_y, n_tm10_pos_count, a_tm10_x, a_tm10_y) as "tm.10",
            (n_tm11_x, n_tm11_y, n_tm11_pos_count, a_tm11_x, a_tm11_y) as "tm.11",
            (n_opp1_x, n_opp1_y, n_opp1_pos_count, a_opp1_x, a_opp1_y) as "opp.1",
            (n_opp2_x, n_opp2_y, n_opp2_pos_count, a_opp2_x, a_opp2_y) as "opp.2",
            (n_opp3_x, n_opp3_y, n_opp3_pos_count, a_opp3_x, a_opp3_y) as "opp.3",
            (n_opp4_x, n_opp4_y, n_opp4_pos_count, a_opp4_x, a_opp4_y) as "opp.4",
            (n_opp5_x, n_opp5_y, n_opp5_pos_count, a_opp5_x, a_opp5_y) as "opp.5",
            (n_opp6_x, n_opp6_y, n_opp6_pos_count, a_opp6_x, a_opp6_y) as "opp.6",
            (n_opp7_x, n_opp7_y, n_opp7_pos_count, a_opp7_x, a_opp7_y) as "opp.7",
            (n_opp8_x, n_opp8_y, n_opp8_pos_count, a_opp8_x, a_opp8_y) as "opp.8",
            (n_opp9_x, n_opp9_y, n_opp9_pos_count, a_opp9_x, a_opp9_y) as "opp.9",
            (n_opp10_x, n_opp10_y, n_opp10_pos_count, a_opp10_x, a_opp10_y) as "opp.10",
            (n_opp11_x, n_opp11_y, n_opp11_pos_count, a_opp11_x, a_opp11_y) as "opp.11"
        )
    )

),

measured as (

    select
        batch_id,
        game_id,
        cycle,
        observer_unum,
        split_part(slot, '.', 1) as object,
        nullif(split_part(slot, '.', 2)::tinyint, 0) as unum,
        n_x,
        n_y,
        n_pos_count,
        a_x,
        a_y,
        sqrt((a_x - obs_x) ** 2 + (a_y - obs_y) ** 2) as distance,
        sqrt((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as error
    from unpivoted

),

final as (

    select
        batch_id,
        game_id,
        cycle,
        object,
        unum,
        case object when 'ball' then 'ball' else 'player' end as object_class,
        case object when 'tm' then 'teammate' when 'opp' then 'opponent' end as team,
        coalesce(object = 'tm' and unum = observer_unum, false) as is_observer,
        n_x is null as is_unknown,
        n_x,
        n_y,
        n_pos_count,
        a_x,
        a_y,
        distance,
        case when distance < 3 then '0-3 m' when distance < 20 then '3-20 m' when distance < 40 then '20-40 m' when distance >= 40 then '40+ m' end as distance_band,
        error
    from measured

)

select * from final
