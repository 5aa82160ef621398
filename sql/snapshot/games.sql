-- games: the current manifest row of every game in the lake, with its rows in the lake and the
-- PlayOn sequences the warehouse cut it into (start cycle and length, in sequence_id order): what
-- pipeline.snapshot.build plans a snapshot from (it orders the games and chooses among them).
with

games as (

    select * from stg_games

),

sequences as (

    select
        batch_id,
        game_id,
        sum(length) as lake_rows,
        list(start_cycle order by sequence_id) as sequence_starts,
        list(length order by sequence_id) as sequence_lengths
    from int_playon_sequences
    group by batch_id, game_id

),

final as (

    select
        games.*,
        sequences.lake_rows,
        sequences.sequence_starts,
        sequences.sequence_lengths
    from games
    join sequences using (batch_id, game_id)

)

select * from final
