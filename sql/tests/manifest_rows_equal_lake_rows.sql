-- Every current manifest row has its lake partition with the same number of rows, and every
-- partition has a manifest row.
with

games as (

    select batch_id, game_id, source_name, rows from stg_games

),

lake as (

    select batch_id, game_id, count(*) as lake_rows from stg_frames group by batch_id, game_id

),

compared as (

    select
        coalesce(games.batch_id, lake.batch_id) as batch_id,
        coalesce(games.game_id, lake.game_id) as game_id,
        games.source_name,
        games.rows as manifest_rows,
        lake.lake_rows
    from games
    full outer join lake
        on games.batch_id = lake.batch_id
        and games.game_id = lake.game_id

),

final as (

    select
        *,
        case
            when lake_rows is null then 'manifest row without a lake partition'
            when manifest_rows is null and source_name is null then 'lake partition without a manifest row'
            else 'row counts differ'
        end as problem
    from compared
    where manifest_rows is distinct from lake_rows

)

select * from final
