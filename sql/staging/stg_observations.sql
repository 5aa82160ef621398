-- stg_observations: the frames long, one row per (batch, game, cycle, world, object, unum).
-- world: noisy | accurate; object: ball | tm | opp; unum NULL for the ball.
-- Generated from pipeline/schema.py by `python -m pipeline.warehouse generate`; do not edit.
with

frames as (

    select * from stg_frames

),

unpivoted as (

    from frames unpivot include nulls (
        (x, y, pos_count, vx, vy, vel_count, body, body_count) for slot in (
            (n_ball_x, n_ball_y, n_ball_pos_count, n_ball_vx, n_ball_vy, n_ball_vel_count, n_ball_body, n_ball_body_count) as "n.ball.0",
            (n_tm1_x, n_tm1_y, n_tm1_pos_count, n_tm1_vx, n_tm1_vy, n_tm1_vel_count, n_tm1_body, n_tm1_body_count) as "n.tm.1",
            (n_tm2_x, n_tm2_y, n_tm2_pos_count, n_tm2_vx, n_tm2_vy, n_tm2_vel_count, n_tm2_body, n_tm2_body_count) as "n.tm.2",
            (n_tm3_x, n_tm3_y, n_tm3_pos_count, n_tm3_vx, n_tm3_vy, n_tm3_vel_count, n_tm3_body, n_tm3_body_count) as "n.tm.3",
            (n_tm4_x, n_tm4_y, n_tm4_pos_count, n_tm4_vx, n_tm4_vy, n_tm4_vel_count, n_tm4_body, n_tm4_body_count) as "n.tm.4",
            (n_tm5_x, n_tm5_y, n_tm5_pos_count, n_tm5_vx, n_tm5_vy, n_tm5_vel_count, n_tm5_body, n_tm5_body_count) as "n.tm.5",
            (n_tm6_x, n_tm6_y, n_tm6_pos_count, n_tm6_vx, n_tm6_vy, n_tm6_vel_count, n_tm6_body, n_tm6_body_count) as "n.tm.6",
            (n_tm7_x, n_tm7_y, n_tm7_pos_count, n_tm7_vx, n_tm7_vy, n_tm7_vel_count, n_tm7_body, n_tm7_body_count) as "n.tm.7",
            (n_tm8_x, n_tm8_y, n_tm8_pos_count, n_tm8_vx, n_tm8_vy, n_tm8_vel_count, n_tm8_body, n_tm8_body_count) as "n.tm.8",
            (n_tm9_x, n_tm9_y, n_tm9_pos_count, n_tm9_vx, n_tm9_vy, n_tm9_vel_count, n_tm9_body, n_tm9_body_count) as "n.tm.9",
            (n_tm10_x, n_tm10_y, n_tm10_pos_count, n_tm10_vx, n_tm10_vy, n_tm10_vel_count, n_tm10_body, n_tm10_body_count) as "n.tm.10",
            (n_tm11_x, n_tm11_y, n_tm11_pos_count, n_tm11_vx, n_tm11_vy, n_tm11_vel_count, n_tm11_body, n_tm11_body_count) as "n.tm.11",
            (n_opp1_x, n_opp1_y, n_opp1_pos_count, n_opp1_vx, n_opp1_vy, n_opp1_vel_count, n_opp1_body, n_opp1_body_count) as "n.opp.1",
            (n_opp2_x, n_opp2_y, n_opp2_pos_count, n_opp2_vx, n_opp2_vy, n_opp2_vel_count, n_opp2_body, n_opp2_body_count) as "n.opp.2",
            (n_opp3_x, n_opp3_y, n_opp3_pos_count, n_opp3_vx, n_opp3_vy, n_opp3_vel_count, n_opp3_body, n_opp3_body_count) as "n.opp.3",
            (n_opp4_x, n_opp4_y, n_opp4_pos_count, n_opp4_vx, n_opp4_vy, n_opp4_vel_count, n_opp4_body, n_opp4_body_count) as "n.opp.4",
            (n_opp5_x, n_opp5_y, n_opp5_pos_count, n_opp5_vx, n_opp5_vy, n_opp5_vel_count, n_opp5_body, n_opp5_body_count) as "n.opp.5",
            (n_opp6_x, n_opp6_y, n_opp6_pos_count, n_opp6_vx, n_opp6_vy, n_opp6_vel_count, n_opp6_body, n_opp6_body_count) as "n.opp.6",
            (n_opp7_x, n_opp7_y, n_opp7_pos_count, n_opp7_vx, n_opp7_vy, n_opp7_vel_count, n_opp7_body, n_opp7_body_count) as "n.opp.7",
            (n_opp8_x, n_opp8_y, n_opp8_pos_count, n_opp8_vx, n_opp8_vy, n_opp8_vel_count, n_opp8_body, n_opp8_body_count) as "n.opp.8",
            (n_opp9_x, n_opp9_y, n_opp9_pos_count, n_opp9_vx, n_opp9_vy, n_opp9_vel_count, n_opp9_body, n_opp9_body_count) as "n.opp.9",
            (n_opp10_x, n_opp10_y, n_opp10_pos_count, n_opp10_vx, n_opp10_vy, n_opp10_vel_count, n_opp10_body, n_opp10_body_count) as "n.opp.10",
            (n_opp11_x, n_opp11_y, n_opp11_pos_count, n_opp11_vx, n_opp11_vy, n_opp11_vel_count, n_opp11_body, n_opp11_body_count) as "n.opp.11",
            (a_ball_x, a_ball_y, a_ball_pos_count, a_ball_vx, a_ball_vy, a_ball_vel_count, a_ball_body, a_ball_body_count) as "a.ball.0",
            (a_tm1_x, a_tm1_y, a_tm1_pos_count, a_tm1_vx, a_tm1_vy, a_tm1_vel_count, a_tm1_body, a_tm1_body_count) as "a.tm.1",
            (a_tm2_x, a_tm2_y, a_tm2_pos_count, a_tm2_vx, a_tm2_vy, a_tm2_vel_count, a_tm2_body, a_tm2_body_count) as "a.tm.2",
            (a_tm3_x, a_tm3_y, a_tm3_pos_count, a_tm3_vx, a_tm3_vy, a_tm3_vel_count, a_tm3_body, a_tm3_body_count) as "a.tm.3",
            (a_tm4_x, a_tm4_y, a_tm4_pos_count, a_tm4_vx, a_tm4_vy, a_tm4_vel_count, a_tm4_body, a_tm4_body_count) as "a.tm.4",
            (a_tm5_x, a_tm5_y, a_tm5_pos_count, a_tm5_vx, a_tm5_vy, a_tm5_vel_count, a_tm5_body, a_tm5_body_count) as "a.tm.5",
            (a_tm6_x, a_tm6_y, a_tm6_pos_count, a_tm6_vx, a_tm6_vy, a_tm6_vel_count, a_tm6_body, a_tm6_body_count) as "a.tm.6",
            (a_tm7_x, a_tm7_y, a_tm7_pos_count, a_tm7_vx, a_tm7_vy, a_tm7_vel_count, a_tm7_body, a_tm7_body_count) as "a.tm.7",
            (a_tm8_x, a_tm8_y, a_tm8_pos_count, a_tm8_vx, a_tm8_vy, a_tm8_vel_count, a_tm8_body, a_tm8_body_count) as "a.tm.8",
            (a_tm9_x, a_tm9_y, a_tm9_pos_count, a_tm9_vx, a_tm9_vy, a_tm9_vel_count, a_tm9_body, a_tm9_body_count) as "a.tm.9",
            (a_tm10_x, a_tm10_y, a_tm10_pos_count, a_tm10_vx, a_tm10_vy, a_tm10_vel_count, a_tm10_body, a_tm10_body_count) as "a.tm.10",
            (a_tm11_x, a_tm11_y, a_tm11_pos_count, a_tm11_vx, a_tm11_vy, a_tm11_vel_count, a_tm11_body, a_tm11_body_count) as "a.tm.11",
            (a_opp1_x, a_opp1_y, a_opp1_pos_count, a_opp1_vx, a_opp1_vy, a_opp1_vel_count, a_opp1_body, a_opp1_body_count) as "a.opp.1",
            (a_opp2_x, a_opp2_y, a_opp2_pos_count, a_opp2_vx, a_opp2_vy, a_opp2_vel_count, a_opp2_body, a_opp2_body_count) as "a.opp.2",
            (a_opp3_x, a_opp3_y, a_opp3_pos_count, a_opp3_vx, a_opp3_vy, a_opp3_vel_count, a_opp3_body, a_opp3_body_count) as "a.opp.3",
            (a_opp4_x, a_opp4_y, a_opp4_pos_count, a_opp4_vx, a_opp4_vy, a_opp4_vel_count, a_opp4_body, a_opp4_body_count) as "a.opp.4",
            (a_opp5_x, a_opp5_y, a_opp5_pos_count, a_opp5_vx, a_opp5_vy, a_opp5_vel_count, a_opp5_body, a_opp5_body_count) as "a.opp.5",
            (a_opp6_x, a_opp6_y, a_opp6_pos_count, a_opp6_vx, a_opp6_vy, a_opp6_vel_count, a_opp6_body, a_opp6_body_count) as "a.opp.6",
            (a_opp7_x, a_opp7_y, a_opp7_pos_count, a_opp7_vx, a_opp7_vy, a_opp7_vel_count, a_opp7_body, a_opp7_body_count) as "a.opp.7",
            (a_opp8_x, a_opp8_y, a_opp8_pos_count, a_opp8_vx, a_opp8_vy, a_opp8_vel_count, a_opp8_body, a_opp8_body_count) as "a.opp.8",
            (a_opp9_x, a_opp9_y, a_opp9_pos_count, a_opp9_vx, a_opp9_vy, a_opp9_vel_count, a_opp9_body, a_opp9_body_count) as "a.opp.9",
            (a_opp10_x, a_opp10_y, a_opp10_pos_count, a_opp10_vx, a_opp10_vy, a_opp10_vel_count, a_opp10_body, a_opp10_body_count) as "a.opp.10",
            (a_opp11_x, a_opp11_y, a_opp11_pos_count, a_opp11_vx, a_opp11_vy, a_opp11_vel_count, a_opp11_body, a_opp11_body_count) as "a.opp.11"
        )
    )

),

final as (

    select
        batch_id,
        game_id,
        cycle,
        case split_part(slot, '.', 1) when 'n' then 'noisy' else 'accurate' end as world,
        split_part(slot, '.', 2) as object,
        nullif(split_part(slot, '.', 3)::tinyint, 0) as unum,
        x,
        y,
        pos_count,
        vx,
        vy,
        vel_count,
        body,
        body_count
    from unpivoted

)

select * from final
