-- object_kind: 'view' or 'table' for the name $1 in the main schema (no row: neither).
with

views as (

    select 'view' as kind
    from duckdb_views()
    where view_name = $1
        and schema_name = 'main'
        and not internal

),

tables as (

    select 'table' as kind
    from duckdb_tables()
    where table_name = $1
        and schema_name = 'main'

),

final as (

    select kind from views
    union all
    select kind from tables

)

select * from final
