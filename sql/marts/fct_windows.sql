-- fct_windows: one row per (lookback, window) of one snapshot: an index into the snapshot's
-- feature array (inputs are rows end_row - lookback + 1 .. end_row), not a copy.
-- materialized: snapshot (rendered by pipeline.snapshot.build, copied to windows.parquet;
-- the fct_windows view in ss2d.duckdb unions every snapshot's file)
-- Targets: accurate x, y of the opponents at the last step (metres). Strata: the noisy
-- pos_count at the last step (NULL = unknown) and the accurate observer distance (metres,
-- rounded to the snapshot contract's pipeline.snapshot.DIST_STEP: dist_steps_per_m is its inverse).
{% import "macros/objects.sql" as objects_of %}
with

snapshot_games as (

    -- the builder's games: a temporary table of its connection while it builds (so that a
    -- killed build leaves no rows in dim_snapshot_games), dim_snapshot_games once recorded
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
        {{ objects_of.observer("x") }} as obs_x,
        {{ objects_of.observer("y") }} as obs_y,
        -- the targets (a_opp1_x, a_opp1_y, ... a_opp11_y), then the opponents' noisy pos_counts
        columns('^a_opp\d+_[xy]$'),
        columns('^n_opp\d+_pos_count$')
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
        {% for o in opponents %}
        (round(sqrt((frames.a_{{ o }}_x - frames.obs_x) * (frames.a_{{ o }}_x - frames.obs_x)
            + (frames.a_{{ o }}_y - frames.obs_y) * (frames.a_{{ o }}_y - frames.obs_y)) * {{ dist_steps_per_m }})
            / {{ dist_steps_per_m }})::float as dist_{{ o }}{{ "," if not loop.last }}
        {% endfor %}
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
        columns('^a_opp\d+_[xy]$'),
        columns('^n_opp\d+_pos_count$'),
        columns('^dist_opp\d+$')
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
