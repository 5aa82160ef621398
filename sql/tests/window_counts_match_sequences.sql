-- A sequence of n rows has max(n - L + 1, 0) windows of lookback L in every snapshot that holds
-- its game (sequences shorter than L have none).
with

snapshots as (

    select
        snapshot_id,
        unnest(from_json(parameters -> 'lookbacks', '["integer"]')) as lookback
    from dim_snapshots

),

snapshot_games as (

    select snapshot_id, batch_id, game_id from dim_snapshot_games

),

sequences as (

    select batch_id, game_id, sequence_id, length from int_playon_sequences

),

windows as (

    select snapshot_id, game_id, sequence_id, lookback, count(*) as windows
    from fct_windows
    group by all

),

expected as (

    select
        snapshots.snapshot_id,
        sequences.game_id,
        sequences.sequence_id,
        snapshots.lookback,
        greatest(sequences.length - snapshots.lookback + 1, 0) as windows
    from snapshots
    join snapshot_games using (snapshot_id)
    join sequences using (batch_id, game_id)
    -- only snapshots whose files are on disk
    where snapshots.snapshot_id in (select distinct snapshot_id from fct_windows)

),

compared as (

    select
        coalesce(expected.snapshot_id, windows.snapshot_id) as snapshot_id,
        coalesce(expected.game_id, windows.game_id) as game_id,
        coalesce(expected.sequence_id, windows.sequence_id) as sequence_id,
        coalesce(expected.lookback, windows.lookback) as lookback,
        coalesce(expected.windows, 0) as expected_windows,
        coalesce(windows.windows, 0) as windows
    from expected
    full outer join windows
        on expected.snapshot_id = windows.snapshot_id
        and expected.game_id = windows.game_id
        and expected.sequence_id = windows.sequence_id
        and expected.lookback = windows.lookback

),

final as (

    select * from compared
    where expected_windows != windows
        and game_id in (select game_id from sequences)

)

select * from final
