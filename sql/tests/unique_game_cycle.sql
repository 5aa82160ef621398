-- A game has one row per cycle in the lake (the same game in two batches counts as a duplicate).
with

frames as (

    select batch_id, game_id, cycle from stg_frames

),

final as (

    select
        game_id,
        cycle,
        count(*) as rows,
        string_agg(distinct batch_id, ', ') as batches
    from frames
    group by game_id, cycle
    having count(*) > 1

)

select * from final
