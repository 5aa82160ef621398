-- fct_windows: one row per (lookback, window) of one snapshot: an index into the snapshot's
-- feature array (inputs are rows end_row - lookback + 1 .. end_row), not a copy.
-- materialized: snapshot (rendered by pipeline.snapshot.build, copied to windows.parquet;
-- the fct_windows view in ss2d.duckdb unions every snapshot's file)
-- Targets: accurate x, y of the opponents at the last step (metres). Strata: the noisy
-- pos_count at the last step (NULL = unknown) and the accurate observer distance (metres,
-- rounded to 1/128 m).
-- Generated from pipeline/schema.py by `python -m pipeline.warehouse generate`; do not edit.
with

snapshot_games as (

    select * from {{ snapshot_games }}
    where snapshot_id = '{{ snapshot_id }}'

),

sequences as (

    select * from int_playon_sequences

),

lookbacks as (

    select unnest({{ lookbacks }})::smallint as lookback

),

frames as (

    select
        frames.batch_id,
        frames.game_id,
        frames.cycle,
        (row_number() over (partition by frames.batch_id, frames.game_id order by frames.cycle) - 1) as game_row,
        case observer_unum when 1 then frames.a_tm1_x when 2 then frames.a_tm2_x when 3 then frames.a_tm3_x when 4 then frames.a_tm4_x when 5 then frames.a_tm5_x when 6 then frames.a_tm6_x when 7 then frames.a_tm7_x when 8 then frames.a_tm8_x when 9 then frames.a_tm9_x when 10 then frames.a_tm10_x when 11 then frames.a_tm11_x end as obs_x,
        case observer_unum when 1 then frames.a_tm1_y when 2 then frames.a_tm2_y when 3 then frames.a_tm3_y when 4 then frames.a_tm4_y when 5 then frames.a_tm5_y when 6 then frames.a_tm6_y when 7 then frames.a_tm7_y when 8 then frames.a_tm8_y when 9 then frames.a_tm9_y when 10 then frames.a_tm10_y when 11 then frames.a_tm11_y end as obs_y,
        frames.a_opp1_x,
        frames.a_opp1_y,
        frames.a_opp2_x,
        frames.a_opp2_y,
        frames.a_opp3_x,
        frames.a_opp3_y,
        frames.a_opp4_x,
        frames.a_opp4_y,
        frames.a_opp5_x,
        frames.a_opp5_y,
        frames.a_opp6_x,
        frames.a_opp6_y,
        frames.a_opp7_x,
        frames.a_opp7_y,
        frames.a_opp8_x,
        frames.a_opp8_y,
        frames.a_opp9_x,
        frames.a_opp9_y,
        frames.a_opp10_x,
        frames.a_opp10_y,
        frames.a_opp11_x,
        frames.a_opp11_y,
        frames.n_opp1_pos_count,
        frames.n_opp2_pos_count,
        frames.n_opp3_pos_count,
        frames.n_opp4_pos_count,
        frames.n_opp5_pos_count,
        frames.n_opp6_pos_count,
        frames.n_opp7_pos_count,
        frames.n_opp8_pos_count,
        frames.n_opp9_pos_count,
        frames.n_opp10_pos_count,
        frames.n_opp11_pos_count
    from stg_frames as frames
    join snapshot_games using (batch_id, game_id)
    -- the builder renders constant game filters here (DuckDB then opens only those partitions)
    where {{ games_filter }}

),

steps as (

    select
        frames.*,
        sequences.sequence_id,
        frames.cycle - sequences.start_cycle as step,
        (round(sqrt((frames.a_opp1_x - frames.obs_x) * (frames.a_opp1_x - frames.obs_x) + (frames.a_opp1_y - frames.obs_y) * (frames.a_opp1_y - frames.obs_y)) * 128) / 128)::float as dist_opp1,
        (round(sqrt((frames.a_opp2_x - frames.obs_x) * (frames.a_opp2_x - frames.obs_x) + (frames.a_opp2_y - frames.obs_y) * (frames.a_opp2_y - frames.obs_y)) * 128) / 128)::float as dist_opp2,
        (round(sqrt((frames.a_opp3_x - frames.obs_x) * (frames.a_opp3_x - frames.obs_x) + (frames.a_opp3_y - frames.obs_y) * (frames.a_opp3_y - frames.obs_y)) * 128) / 128)::float as dist_opp3,
        (round(sqrt((frames.a_opp4_x - frames.obs_x) * (frames.a_opp4_x - frames.obs_x) + (frames.a_opp4_y - frames.obs_y) * (frames.a_opp4_y - frames.obs_y)) * 128) / 128)::float as dist_opp4,
        (round(sqrt((frames.a_opp5_x - frames.obs_x) * (frames.a_opp5_x - frames.obs_x) + (frames.a_opp5_y - frames.obs_y) * (frames.a_opp5_y - frames.obs_y)) * 128) / 128)::float as dist_opp5,
        (round(sqrt((frames.a_opp6_x - frames.obs_x) * (frames.a_opp6_x - frames.obs_x) + (frames.a_opp6_y - frames.obs_y) * (frames.a_opp6_y - frames.obs_y)) * 128) / 128)::float as dist_opp6,
        (round(sqrt((frames.a_opp7_x - frames.obs_x) * (frames.a_opp7_x - frames.obs_x) + (frames.a_opp7_y - frames.obs_y) * (frames.a_opp7_y - frames.obs_y)) * 128) / 128)::float as dist_opp7,
        (round(sqrt((frames.a_opp8_x - frames.obs_x) * (frames.a_opp8_x - frames.obs_x) + (frames.a_opp8_y - frames.obs_y) * (frames.a_opp8_y - frames.obs_y)) * 128) / 128)::float as dist_opp8,
        (round(sqrt((frames.a_opp9_x - frames.obs_x) * (frames.a_opp9_x - frames.obs_x) + (frames.a_opp9_y - frames.obs_y) * (frames.a_opp9_y - frames.obs_y)) * 128) / 128)::float as dist_opp9,
        (round(sqrt((frames.a_opp10_x - frames.obs_x) * (frames.a_opp10_x - frames.obs_x) + (frames.a_opp10_y - frames.obs_y) * (frames.a_opp10_y - frames.obs_y)) * 128) / 128)::float as dist_opp10,
        (round(sqrt((frames.a_opp11_x - frames.obs_x) * (frames.a_opp11_x - frames.obs_x) + (frames.a_opp11_y - frames.obs_y) * (frames.a_opp11_y - frames.obs_y)) * 128) / 128)::float as dist_opp11
    from frames
    join sequences
        on frames.batch_id = sequences.batch_id
        and frames.game_id = sequences.game_id
        -- cycle - row is constant along a sequence (the gap grouping)
        and frames.cycle - frames.game_row = sequences.start_cycle - sequences.start_row

),

windows as (

    select
        snapshot_games.snapshot_id,
        steps.game_id,
        steps.batch_id,
        steps.sequence_id::integer as sequence_id,
        lookbacks.lookback,
        steps.cycle as end_cycle,
        (snapshot_games.row_start + steps.game_row)::bigint as end_row,
        snapshot_games.split,
        steps.a_opp1_x,
        steps.a_opp1_y,
        steps.a_opp2_x,
        steps.a_opp2_y,
        steps.a_opp3_x,
        steps.a_opp3_y,
        steps.a_opp4_x,
        steps.a_opp4_y,
        steps.a_opp5_x,
        steps.a_opp5_y,
        steps.a_opp6_x,
        steps.a_opp6_y,
        steps.a_opp7_x,
        steps.a_opp7_y,
        steps.a_opp8_x,
        steps.a_opp8_y,
        steps.a_opp9_x,
        steps.a_opp9_y,
        steps.a_opp10_x,
        steps.a_opp10_y,
        steps.a_opp11_x,
        steps.a_opp11_y,
        steps.n_opp1_pos_count,
        steps.n_opp2_pos_count,
        steps.n_opp3_pos_count,
        steps.n_opp4_pos_count,
        steps.n_opp5_pos_count,
        steps.n_opp6_pos_count,
        steps.n_opp7_pos_count,
        steps.n_opp8_pos_count,
        steps.n_opp9_pos_count,
        steps.n_opp10_pos_count,
        steps.n_opp11_pos_count,
        steps.dist_opp1,
        steps.dist_opp2,
        steps.dist_opp3,
        steps.dist_opp4,
        steps.dist_opp5,
        steps.dist_opp6,
        steps.dist_opp7,
        steps.dist_opp8,
        steps.dist_opp9,
        steps.dist_opp10,
        steps.dist_opp11
    from steps
    join snapshot_games using (batch_id, game_id)
    cross join lookbacks
    -- a window of L rows ends at step L - 1 of its sequence or later: none crosses a gap
    where steps.step >= lookbacks.lookback - 1

),

final as (

    select * from windows

)

select * from final
