"""Readers and writers per layout, chosen by sniffing the first line.

Examples
--------
>>> from pipeline.formats import LAYOUTS
>>> sorted(LAYOUTS)
['A', 'B', 'C']
"""

from __future__ import annotations

from pipeline.formats.base import Layout, ParseFailure, to_matrix, from_columns
from pipeline.formats.layout_a import LayoutA
from pipeline.formats.layout_b import LayoutB
from pipeline.formats.layout_c import LayoutC

#: Every known layout, by name. A new layout is a new class added here.
LAYOUTS: dict[str, Layout] = {cls.name: cls() for cls in (LayoutA, LayoutB, LayoutC)}


def sniff(first_line: str) -> Layout | None:
    """The layout whose signature the first line (header or data) has, else None."""
    line = first_line.lstrip("\ufeff").rstrip("\r\n")
    for layout in LAYOUTS.values():
        if layout.matches(line):
            return layout
    return None


__all__ = ["LAYOUTS", "Layout", "LayoutA", "LayoutB", "LayoutC", "ParseFailure", "sniff", "to_matrix",
           "from_columns"]
