"""What the window SQL takes from the snapshot contract: the step the window mart rounds
distances to, and the columns of the empty ``fct_windows`` relation (a warehouse with no snapshot).

Nothing in ``sql/`` is generated any more: the model files loop over the schema themselves
(``pipeline.warehouse.sqlfiles``).
"""

from __future__ import annotations

from pipeline import snapshot

#: Window strata: distances are rounded to this step (metres) so that the column compresses.
DIST_STEP = 1.0 / 128


def window_columns_sql() -> list[tuple[str, str]]:
    """(name, DuckDB type) of a snapshot's ``windows.parquet`` (the ``fct_windows`` rows), declared
    by the snapshot's contract (``pipeline.snapshot.WINDOW_COLUMNS``)."""
    return list(snapshot.WINDOW_COLUMNS)
