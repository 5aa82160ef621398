-- window_counts: windows per (lookback, split) of a windows.parquet the build just wrote (the
-- manifest's counts). Parameters: {{ windows_file }}, the file's quoted path.
with

windows as (

    select lookback, split from read_parquet({{ windows_file }})

),

final as (

    select lookback, split, count(*) as n from windows group by all

)

select * from final
