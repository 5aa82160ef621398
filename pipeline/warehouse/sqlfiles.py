"""SQL kept as files under ``sql/``, read by name and filled by ``render``: the one loader.

Every non-trivial statement the project runs lives in a ``.sql`` file (the model layers,
the analyses, the assertions, and the statements the Python modules run); a module asks for
it by its path under ``sql/`` without the suffix.

A file is a Jinja template (as dbt's models are): ``{{ name }}`` is a value the caller gives
(a placeholder without one is an error), and the repetition over the schema is written in the
file itself, as a ``{% for %}`` over the names of ``CONTEXT`` (the frame columns with their
DuckDB types, the objects, the teammates and opponents of ``pipeline.schema``), or as DuckDB's
own ``columns('regex')``. Nothing in ``sql/`` is generated.

Examples
--------
>>> render("select {{ x }} as x", x=1)
'select 1 as x'
>>> render("select {% for o in opponents[:2] %}a_{{ o }}_x{{ ', ' if not loop.last }}{% endfor %}")
'select a_opp1_x, a_opp2_x'
>>> "select" in statement("analysis/pos_count_distribution").lower()
True
>>> sql_type(schema.COLUMN_BY_NAME["n_opp5_pos_count"].type)
'smallint'
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import jinja2
import jinja2.meta
import pyarrow as pa

from pipeline import schema
from pipeline.paths import SQL_DIR

#: what marks a file as a template (a file without either is run as it is)
TEMPLATE = re.compile(r"\{\{|\{%")


def sql_type(t: pa.DataType) -> str:
    """The DuckDB type of an Arrow type of ``pipeline.schema``."""
    return {pa.int16(): "smallint", pa.int32(): "integer", pa.float32(): "float", pa.int8(): "tinyint",
            pa.int64(): "bigint", pa.string(): "varchar", pa.float64(): "double"}[t]


def frame_columns_sql() -> list[tuple[str, str]]:
    """(name, DuckDB type) of ``stg_frames``: partition keys, then the canonical columns."""
    return [("batch_id", "varchar"), ("game_id", "varchar")] + [(c.name, sql_type(c.type)) for c in schema.COLUMNS]


def empty_relation(columns: list[tuple[str, str]]) -> str:
    """A relation with these (name, DuckDB type) columns and no row."""
    cols = ", ".join(f"null::{t} as {n}" for n, t in columns)
    return f"(select {cols} limit 0)"


#: The names every template may loop over (all from ``pipeline.schema``).
CONTEXT = {
    "frame_columns": tuple(frame_columns_sql()),
    "objects": schema.OBJECTS,  # ball, tm1..tm11, opp1..opp11: slot 0, 1-11, 12-22
    "teammates": schema.TEAMMATES,
    "opponents": schema.OPPONENTS,
    "n_players": schema.N_PLAYERS,
}

#: templates import the macros of ``sql/macros/`` by their path under ``sql/``
_ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(SQL_DIR), undefined=jinja2.StrictUndefined,
                          autoescape=False, keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True)
_ENV.globals.update(CONTEXT)  # so that the imported macros see them too


@functools.lru_cache(maxsize=256)
def _template(text: str) -> jinja2.Template:
    return _ENV.from_string(text)


def render(text: str, **params) -> str:
    """Fill the template ``text`` from ``params`` (over ``CONTEXT``); a value it uses that is not
    given is a ``KeyError`` naming it."""
    try:
        return _template(text).render(params)
    except jinja2.UndefinedError as exc:
        name = re.search(r"'(\w+)' is undefined", str(exc))
        raise KeyError(f"SQL template needs a value for {{{{ {name.group(1) if name else exc} }}}}") from None


def parameters(text: str) -> set[str]:
    """The values template ``text`` needs from its caller (its names outside ``CONTEXT``).

    >>> sorted(parameters("select {{ a }} from {% for o in objects %}{{ b }}{% endfor %}"))
    ['a', 'b']
    """
    return jinja2.meta.find_undeclared_variables(_ENV.parse(text)) - set(CONTEXT)


def path(name: str, sql_dir: Path = SQL_DIR) -> Path:
    """``sql/<name>.sql``."""
    return sql_dir / f"{name}.sql"


@functools.lru_cache(maxsize=None)
def _text(p: Path) -> str:
    return p.read_text()


def statement(name: str, sql_dir: Path = SQL_DIR, **params) -> str:
    """The text of ``sql/<name>.sql``, rendered from ``params`` (a file that is no template is
    returned as it is)."""
    text = _text(path(name, sql_dir))
    return render(text, **params) if params or TEMPLATE.search(text) else text
