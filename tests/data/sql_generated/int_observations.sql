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
        -- one row per object: unnest zips the lists; slot 0 ball, 1-11 teammates, 12-22 opponents
        unnest(range(23)) as slot,
        unnest([frames.n_ball_x, frames.n_tm1_x, frames.n_tm2_x, frames.n_tm3_x, frames.n_tm4_x, frames.n_tm5_x, frames.n_tm6_x, frames.n_tm7_x, frames.n_tm8_x, frames.n_tm9_x, frames.n_tm10_x, frames.n_tm11_x, frames.n_opp1_x, frames.n_opp2_x, frames.n_opp3_x, frames.n_opp4_x, frames.n_opp5_x, frames.n_opp6_x, frames.n_opp7_x, frames.n_opp8_x, frames.n_opp9_x, frames.n_opp10_x, frames.n_opp11_x]) as n_x,
        unnest([frames.n_ball_y, frames.n_tm1_y, frames.n_tm2_y, frames.n_tm3_y, frames.n_tm4_y, frames.n_tm5_y, frames.n_tm6_y, frames.n_tm7_y, frames.n_tm8_y, frames.n_tm9_y, frames.n_tm10_y, frames.n_tm11_y, frames.n_opp1_y, frames.n_opp2_y, frames.n_opp3_y, frames.n_opp4_y, frames.n_opp5_y, frames.n_opp6_y, frames.n_opp7_y, frames.n_opp8_y, frames.n_opp9_y, frames.n_opp10_y, frames.n_opp11_y]) as n_y,
        unnest([frames.n_ball_pos_count, frames.n_tm1_pos_count, frames.n_tm2_pos_count, frames.n_tm3_pos_count, frames.n_tm4_pos_count, frames.n_tm5_pos_count, frames.n_tm6_pos_count, frames.n_tm7_pos_count, frames.n_tm8_pos_count, frames.n_tm9_pos_count, frames.n_tm10_pos_count, frames.n_tm11_pos_count, frames.n_opp1_pos_count, frames.n_opp2_pos_count, frames.n_opp3_pos_count, frames.n_opp4_pos_count, frames.n_opp5_pos_count, frames.n_opp6_pos_count, frames.n_opp7_pos_count, frames.n_opp8_pos_count, frames.n_opp9_pos_count, frames.n_opp10_pos_count, frames.n_opp11_pos_count]) as n_pos_count,
        unnest([frames.a_ball_x, frames.a_tm1_x, frames.a_tm2_x, frames.a_tm3_x, frames.a_tm4_x, frames.a_tm5_x, frames.a_tm6_x, frames.a_tm7_x, frames.a_tm8_x, frames.a_tm9_x, frames.a_tm10_x, frames.a_tm11_x, frames.a_opp1_x, frames.a_opp2_x, frames.a_opp3_x, frames.a_opp4_x, frames.a_opp5_x, frames.a_opp6_x, frames.a_opp7_x, frames.a_opp8_x, frames.a_opp9_x, frames.a_opp10_x, frames.a_opp11_x]) as a_x,
        unnest([frames.a_ball_y, frames.a_tm1_y, frames.a_tm2_y, frames.a_tm3_y, frames.a_tm4_y, frames.a_tm5_y, frames.a_tm6_y, frames.a_tm7_y, frames.a_tm8_y, frames.a_tm9_y, frames.a_tm10_y, frames.a_tm11_y, frames.a_opp1_y, frames.a_opp2_y, frames.a_opp3_y, frames.a_opp4_y, frames.a_opp5_y, frames.a_opp6_y, frames.a_opp7_y, frames.a_opp8_y, frames.a_opp9_y, frames.a_opp10_y, frames.a_opp11_y]) as a_y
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
        case when slot = 0 then 'ball' when slot <= 11 then 'tm' else 'opp' end as object,
        (case when slot = 0 then null when slot <= 11 then slot else slot - 11 end)::tinyint as unum,
        case when slot = 0 then 'ball' else 'player' end as object_class,
        case when slot = 0 then null when slot <= 11 then 'teammate' else 'opponent' end as team,
        coalesce(slot between 1 and 11 and slot = observer_unum, false) as is_observer,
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
