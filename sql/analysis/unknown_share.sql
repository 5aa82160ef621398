-- Unknown players per game: the mean number of teammate / opponent slots the observer's world
-- model does not hold (of 11; the observer's own slot counts as a teammate), their share, and the
-- rows in which it holds no player at all.
-- plot: bar x=game_id y=unknown_opponents_per_row
with

frames as (

    select
        batch_id,
        game_id,
        11 - list_count(list_value(*columns('^n_tm\d+_x$'))) as unknown_teammates,
        11 - list_count(list_value(*columns('^n_opp\d+_x$'))) as unknown_opponents
    from stg_frames

),

final as (

    select
        batch_id,
        game_id,
        count(*) as rows,
        round(avg(unknown_teammates), 4) as unknown_teammates_per_row,
        round(avg(unknown_opponents), 4) as unknown_opponents_per_row,
        round(avg(unknown_opponents) / 11, 5) as unknown_opponent_share,
        count_if(unknown_teammates + unknown_opponents = 22) as rows_without_players
    from frames
    group by batch_id, game_id
    order by batch_id, game_id

)

select * from final;
