-- int_playon_sequences: one row per PlayOn sequence, a maximal run of consecutive cycles of one
-- game (a row is written only in PlayOn, so any jump in the cycle column is another play mode).
-- Built per game, incrementally (a game's sequences depend on its rows only): refresh adds the
-- games new to the lake and drops those that left it.
-- materialized: incremental
with

frames as (

    -- the refresh renders constant game filters here (DuckDB then opens only those partitions)
    select batch_id, game_id, cycle from stg_frames
    where {{ games_filter }}

),

numbered as (

    select
        batch_id,
        game_id,
        cycle,
        row_number() over (partition by batch_id, game_id order by cycle) - 1 as game_row
    from frames

),

runs as (

    -- cycle - row is constant along a run of consecutive cycles and grows at every gap
    select
        batch_id,
        game_id,
        cycle - game_row as run_key,
        min(cycle) as start_cycle,
        max(cycle) as end_cycle,
        count(*) as length,
        min(game_row) as start_row
    from numbered
    group by batch_id, game_id, run_key

),

ordered as (

    select
        *,
        row_number() over (partition by batch_id, game_id order by start_cycle) - 1 as sequence_no,
        lead(start_cycle) over (partition by batch_id, game_id order by start_cycle) as next_start_cycle
    from runs

),

final as (

    select
        batch_id,
        game_id,
        sequence_no::integer as sequence_id,
        start_cycle::integer as start_cycle,
        end_cycle::integer as end_cycle,
        length::integer as length,
        -- row of the first cycle within the game's rows in cycle order (0-based)
        start_row::bigint as start_row,
        -- cycles missing (other play modes) between this sequence and the next; NULL for the last
        (next_start_cycle - end_cycle - 1)::integer as gap_after,
        case when next_start_cycle is null then 'end of game' else 'gap' end as ended_by
    from ordered

)

select * from final
