-- games: the games a snapshot takes, in its file order: the current manifest row of every game in
-- the lake (of the batches $1 and the games $2; NULL: every one), one per game id (a game stored
-- in several batches is taken from the first batch by id), ordered by game id, with its rows in
-- the lake and the PlayOn sequences the warehouse cut it into (start cycle and length, in
-- sequence_id order): what pipeline.snapshot.plan plans a snapshot from.
with

games as (

    select * from stg_games
    where ($1::varchar[] is null or list_contains($1::varchar[], batch_id))
        and ($2::varchar[] is null or list_contains($2::varchar[], game_id))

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

stored as (

    select
        games.*,
        sequences.lake_rows,
        sequences.sequence_starts,
        sequences.sequence_lengths
    from games
    join sequences using (batch_id, game_id)

),

final as (

    select * from stored
    -- first batch wins
    qualify row_number() over (partition by game_id order by batch_id) = 1
    order by game_id

)

select * from final
