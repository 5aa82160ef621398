{#- Macros over the objects of a frame (pipeline/schema.py): imported by the models that need
    them with `{% import "macros/objects.sql" as objects_of %}`. A slot is an object's place in
    `objects`: 0 the ball, 1-11 the teammates, 12-22 the opponents. -#}

{#- `[frames.<world>_ball_<field>, frames.<world>_tm1_<field>, ..., frames.<world>_opp11_<field>]`:
    one element per slot (unnest then zips such lists into one row per object). -#}
{% macro per_slot(world, field) -%}
[{% for o in objects %}frames.{{ world }}_{{ o }}_{{ field }}{{ ", " if not loop.last }}{% endfor %}]
{%- endmacro %}

{#- The accurate `field` (x or y) of the observer: the teammate whose number is observer_unum
    (NULL when the game has none). -#}
{% macro observer(field) -%}
case observer_unum {% for t in teammates %}when {{ loop.index }} then frames.a_{{ t }}_{{ field }} {% endfor %}end
{%- endmacro %}

{#- The names and class of the object of `slot`, as four columns (each line ends with a comma). -#}
{% macro slot_columns() -%}
case when slot = 0 then 'ball' when slot <= {{ n_players }} then 'tm' else 'opp' end as object,
        (case when slot = 0 then null when slot <= {{ n_players }} then slot else slot - {{ n_players }} end)::tinyint as unum,
        case when slot = 0 then 'ball' else 'player' end as object_class,
        case when slot = 0 then null when slot <= {{ n_players }} then 'teammate' else 'opponent' end as team,
{%- endmacro %}
