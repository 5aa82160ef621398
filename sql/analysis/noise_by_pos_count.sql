-- The paper's noise surface: error of the noisy position against the accurate one (metres) by
-- noisy pos_count and accurate observer distance (5 m bins, distance_m = lower edge), for the
-- players the world model holds (the observer's own slot left out).
-- plot: heatmap x=distance_m y=pos_count value=mean_error where=team:opponent min_samples=100
with

cells as (

    select * from int_observation_cells
    where object_class = 'player'
        and not is_observer
        and not is_unknown

),

binned as (

    select
        team,
        pos_count,
        (distance_m // 5) * 5 as distance_m,
        samples,
        sum_error,
        sum_error_sq
    from cells

),

final as (

    select
        team,
        pos_count,
        distance_m,
        sum(samples)::bigint as samples,
        round(sum(sum_error) / sum(samples), 4) as mean_error,
        round(sqrt(sum(sum_error_sq) / sum(samples)), 4) as rms_error
    from binned
    group by team, pos_count, distance_m
    order by team, pos_count, distance_m

)

select * from final;
