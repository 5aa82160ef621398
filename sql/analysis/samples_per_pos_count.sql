-- The paper's figure: how many samples of opponent 5 (as seen by the observer) there are per
-- noisy pos_count ('unknown' = not held), with the mean noisy error (metres).
-- plot: bar x=pos_count y=samples
with

cells as (

    select * from int_observation_cells
    where object = 'opp' and unum = 5

),

counted as (

    select
        case when is_unknown then null else pos_count end as pos_count,
        sum(samples) as samples,
        sum(sum_error) as sum_error
    from cells
    group by all

),

final as (

    select
        coalesce(pos_count::varchar, 'unknown') as pos_count,
        samples::bigint as samples,
        round(samples / sum(samples) over (), 5) as share,
        round(sum_error / samples, 4) as mean_error
    from counted
    order by counted.pos_count nulls last

)

select * from final;
