-- Every window of every snapshot lies inside one PlayOn sequence of its game, points at the right
-- feature row, and carries its game's frozen split. (Games since removed from the lake are skipped.)
with

windows as (

    select snapshot_id, batch_id, game_id, sequence_id, lookback, end_cycle, end_row, split
    from fct_windows

),

snapshot_games as (

    select snapshot_id, batch_id, game_id, split, row_start from dim_snapshot_games

),

sequences as (

    select * from int_playon_sequences

),

checked as (

    select
        windows.*,
        snapshot_games.split as game_split,
        snapshot_games.row_start,
        sequences.start_cycle,
        sequences.end_cycle as sequence_end_cycle,
        sequences.start_row
    from windows
    left join snapshot_games
        on windows.snapshot_id = snapshot_games.snapshot_id
        and windows.game_id = snapshot_games.game_id
    left join sequences
        on windows.batch_id = sequences.batch_id
        and windows.game_id = sequences.game_id
        and windows.sequence_id = sequences.sequence_id
    where windows.game_id in (select game_id from sequences)

),

final as (

    select
        *,
        case
            when game_split is null then 'game not in dim_snapshot_games'
            when split is distinct from game_split then 'split differs from the game''s split'
            when start_cycle is null then 'no such sequence'
            when end_cycle - lookback + 1 < start_cycle or end_cycle > sequence_end_cycle then 'window crosses its sequence'
            else 'end_row is not the row of end_cycle'
        end as problem
    from checked
    where game_split is null
        or split is distinct from game_split
        or start_cycle is null
        or end_cycle - lookback + 1 < start_cycle
        or end_cycle > sequence_end_cycle
        or end_row != row_start + start_row + (end_cycle - start_cycle)

)

select * from final
