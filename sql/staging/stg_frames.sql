-- stg_frames: one row per (batch, game, cycle): the lake's frames, renamed and cast only.
-- Units: metres, metres per cycle, degrees, counts in cycles (1000 = never known); NULL = unknown.
-- The columns: the partition keys, then every column of pipeline/schema.py in its order, each
-- cast to its DuckDB type (the loop runs over frame_columns, (name, type) pairs).
with

source as (

    select * from {{ frames_source }}

),

final as (

    select
        {% for name, type in frame_columns %}
        {{ name }}::{{ type }} as {{ name }}{{ "," if not loop.last }}
        {% endfor %}
    from source

)

select * from final
