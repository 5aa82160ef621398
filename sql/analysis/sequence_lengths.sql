-- PlayOn sequence lengths (cycles) per batch in 25-cycle bins, with the rows they hold and the
-- share of rows that can end a window of L = 5, 10, 15 (a sequence of n rows ends n - L + 1).
-- plot: bar x=length_lo y=sequences agg=sum
with

sequences as (

    select * from int_playon_sequences

),

binned as (

    select
        batch_id,
        (length // 25) * 25 as length_lo,
        length,
        gap_after
    from sequences

),

final as (

    select
        batch_id,
        length_lo,
        length_lo + 24 as length_hi,
        count(*) as sequences,
        sum(length) as rows,
        round(sum(greatest(length - 4, 0)) / sum(length), 4) as window_share_l5,
        round(sum(greatest(length - 9, 0)) / sum(length), 4) as window_share_l10,
        round(sum(greatest(length - 14, 0)) / sum(length), 4) as window_share_l15,
        round(avg(gap_after), 1) as mean_gap_after
    from binned
    group by batch_id, length_lo
    order by batch_id, length_lo

)

select * from final;
