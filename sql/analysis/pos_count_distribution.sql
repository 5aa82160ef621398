-- How stale is the observer's world model? Noisy pos_count (cycles since last seen; 'unknown' =
-- not held) per batch, object class, team and accurate observer distance band (metres). The
-- observer's own slot is left out. share: within (batch, object class, team, band).
-- plot: line x=pos_count y=share group=distance_band where=team:opponent agg=mean xmax=30
with

cells as (

    select * from int_observation_cells
    where not is_observer

),

banded as (

    select
        batch_id,
        object_class,
        coalesce(team, 'ball') as team,
        case
            when distance_m < 3 then '0-3 m'
            when distance_m < 20 then '3-20 m'
            when distance_m < 40 then '20-40 m'
            else '40+ m'
        end as distance_band,
        case when is_unknown then null else pos_count end as pos_count,
        samples
    from cells

),

counted as (

    select
        batch_id,
        object_class,
        team,
        distance_band,
        pos_count,
        sum(samples) as samples
    from banded
    group by all

),

final as (

    select
        batch_id,
        object_class,
        team,
        distance_band,
        coalesce(pos_count::varchar, 'unknown') as pos_count,
        samples::bigint as samples,
        round(samples / sum(samples) over (partition by batch_id, object_class, team, distance_band), 5) as share
    from counted
    order by batch_id, object_class, team, distance_band, counted.pos_count nulls last

)

select * from final;
