"""SQL kept as files under ``sql/``, read by name and filled by ``render``: the one loader.

Every non-trivial statement the project runs lives in a ``.sql`` file (the model layers,
the analyses, the assertions, and the statements the Python modules run); a module asks for
it by its path under ``sql/`` without the suffix.

Examples
--------
>>> render("select {{ x }} as x", x=1)
'select 1 as x'
>>> "select" in statement("analysis/pos_count_distribution").lower()
True
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

from pipeline.paths import SQL_DIR

PLACEHOLDER = re.compile(r"\{\{\s*(\w+)\s*\}\}")


def render(text: str, **params) -> str:
    """Fill ``{{ name }}`` placeholders; a placeholder without a value is an error."""
    def sub(m):
        if m.group(1) not in params:
            raise KeyError(f"SQL template needs a value for {{{{ {m.group(1)} }}}}")
        return str(params[m.group(1)])
    return PLACEHOLDER.sub(sub, text)


def path(name: str, sql_dir: Path = SQL_DIR) -> Path:
    """``sql/<name>.sql``."""
    return sql_dir / f"{name}.sql"


@functools.lru_cache(maxsize=None)
def _text(p: Path) -> str:
    return p.read_text()


def statement(name: str, sql_dir: Path = SQL_DIR, **params) -> str:
    """The text of ``sql/<name>.sql``, its ``{{ name }}`` placeholders filled from ``params``
    (a file without placeholders is returned as it is)."""
    text = _text(path(name, sql_dir))
    return render(text, **params) if params or PLACEHOLDER.search(text) else text
