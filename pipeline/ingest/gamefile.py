"""One game file: bytes -> checks -> sniffed layout -> canonical table + report + metadata.

This is the unit of work of ingest: it takes a path and returns a small ``GameFile``;
nothing here raises on bad input, the ``report`` says what is wrong.

Examples
--------
>>> from pipeline.ingest.gamefile import parse_name
>>> parse_name("2023-02-15-17-02-33_9_E6000.csv").observer_unum
9
"""

from __future__ import annotations

import datetime as dt
import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pipeline import schema
from pipeline.formats import LAYOUTS, Layout, ParseFailure, sniff
from pipeline.formats.layout_c import CARRIED as C_CARRIED
from pipeline.problems import Reason, Report, make_problem
from pipeline.schema import sequence_ids
from pipeline.ingest.validate import validate_table

NAME_RE = re.compile(r"^(?P<ts>\d{4}-\d{2}-\d{2}-\d{2}-\d{2}-\d{2})_(?P<unum>\d{1,2})_E(?P<port>\d+)\.csv$")
NAME_TEMPLATE = "{ts:%Y-%m-%d-%H-%M-%S}_{unum}_E{port}.csv"
#: Magic numbers of compressed or binary formats a batch directory may hold by mistake.
MAGIC = {b"\x1f\x8b": "gzip", b"PK\x03\x04": "zip", b"BZh": "bzip2", b"\xfd7zXZ\x00": "xz",
         b"\x28\xb5\x2f\xfd": "zstd", b"PAR1": "parquet", b"\x89MCAP": "mcap"}
BOM = b"\xef\xbb\xbf"
GAME_ID_LENGTH = 16
#: The largest file ingest (and ``ss2d inspect``) reads; a larger one is quarantined as
#: ``too_large`` before it is read (a real game is ~10 MB; a 200 MB file made a worker peak at
#: ~900 MB). ``ss2d ingest --max-file-mb`` / the flow's ``max_file_bytes`` override it.
MAX_FILE_BYTES = 100 * 10 ** 6


@dataclass(frozen=True)
class NameInfo:
    kickoff_time: dt.datetime | None
    observer_unum: int | None
    server_port: int | None


#: What a name of the AutoTest form may hold (``Reason.BAD_NAME`` otherwise): a TCP port, and a
#: uniform number of the observing player (``schema.N_PLAYERS`` players a team).
PORT_RANGE = (1, 65535)
UNUM_RANGE = (1, schema.N_PLAYERS)


def name_problem(name: str) -> str | None:
    """What is wrong with a name of the AutoTest form (an impossible date, an unum outside
    1..11, a port outside 1..65535), or None (also for names not of that form).

    >>> name_problem("2026-13-45-10-30-15_9_E6000.csv")
    'kick-off time 2026-13-45-10-30-15 is not a real date and time (YYYY-MM-DD-HH-MM-SS)'
    >>> name_problem("2026-12-12-10-30-15_12_E99999999999.csv")
    'observer unum 12 is outside 1..11'
    """
    m = NAME_RE.match(Path(name).name)
    if not m:
        return None
    try:
        dt.datetime.strptime(m["ts"], "%Y-%m-%d-%H-%M-%S")
    except ValueError:
        return f"kick-off time {m['ts']} is not a real date and time (YYYY-MM-DD-HH-MM-SS)"
    unum, port = int(m["unum"]), int(m["port"])
    if not UNUM_RANGE[0] <= unum <= UNUM_RANGE[1]:
        return f"observer unum {unum} is outside {UNUM_RANGE[0]}..{UNUM_RANGE[1]}"
    if not PORT_RANGE[0] <= port <= PORT_RANGE[1]:
        return f"server port {port} is outside {PORT_RANGE[0]}..{PORT_RANGE[1]}"
    return None


def parse_name(name: str) -> NameInfo:
    """Kick-off time, observer unum and server port from an AutoTest file name (None if it
    does not follow ``YYYY-MM-DD-HH-MM-SS_<unum>_E<port>.csv``, or holds a value that
    ``name_problem`` rejects)."""
    m = NAME_RE.match(Path(name).name)
    if not m or name_problem(name) is not None:
        return NameInfo(None, None, None)
    return NameInfo(dt.datetime.strptime(m["ts"], "%Y-%m-%d-%H-%M-%S"), int(m["unum"]), int(m["port"]))


def format_name(kickoff: dt.datetime, unum: int, port: int) -> str:
    return NAME_TEMPLATE.format(ts=kickoff, unum=unum, port=port)


def game_id_for(sha256: str) -> str:
    """A game is identified by its content: unique across batches that reuse a file name."""
    return "g" + sha256[:GAME_ID_LENGTH]


@dataclass
class GameFile:
    """What one file turned out to be. ``table`` is None when the file could not be parsed."""

    source: str
    sha256: str
    size: int
    report: Report
    table: pa.Table | None = None
    layout: str | None = None
    name_info: NameInfo = field(default_factory=lambda: NameInfo(None, None, None))
    observer_unum: int | None = None

    @property
    def game_id(self) -> str:
        return game_id_for(self.sha256)

    @property
    def ok(self) -> bool:
        return self.report.ok

    def metadata(self) -> dict:
        """Small, JSON-able summary (what workers return)."""
        t = self.table
        rows = t.num_rows if t is not None else 0
        cmin = cmax = None
        if t is not None and rows:
            cmin, cmax = (v.as_py() for v in pc.min_max(t.column("cycle")).values())
        return {"source_name": Path(self.source).name, "sha256": self.sha256, "bytes": self.size,
                "game_id": self.game_id, "layout": self.layout, "rows": rows, "cycle_min": cmin,
                "cycle_max": cmax, "observer_unum": self.observer_unum,
                "kickoff_time": self.name_info.kickoff_time.isoformat() if self.name_info.kickoff_time else None,
                "server_port": self.name_info.server_port, "ok": self.ok,
                "reason": self.report.reason.value if self.report.reason else None,
                "message": None if self.ok else self.report.summary(),
                "problems": [p.to_dict() for p in self.report.problems[:20]]}


def infer_observer(table: pa.Table) -> int | None:
    """The teammate slot the observer itself fills: its self estimate has pos_count 0 most often."""
    if table.num_rows == 0:
        return None
    best, best_share = None, -1.0
    for u in range(1, schema.N_PLAYERS + 1):
        share = pc.mean(pc.fill_null(pc.equal(table.column(f"n_tm{u}_pos_count"), 0), False).cast(pa.int8())).as_py()
        if share > best_share:
            best, best_share = u, share
    return best


def _blank(data: bytes) -> bool:
    """Whether ``data`` holds only whitespace, without copying a 10 MB file (``data.strip()``
    did): the first 64 KB decide for any file with content."""
    if data[:1 << 16].strip():
        return False
    return not data.strip()


def check_bytes(data: bytes, source: str) -> tuple[bytes, Layout | None, Report]:
    """File-level checks before parsing: empty, not text, unknown layout."""
    report = Report(source)
    if data.startswith(BOM):
        data = data[len(BOM):]
    if _blank(data):
        report.add(make_problem(Reason.EMPTY_FILE, source, f"file holds no rows ({len(data)} bytes)"))
        return data, None, report
    for magic, kind in MAGIC.items():
        if data.startswith(magic):
            report.add(make_problem(Reason.NOT_TEXT, source, f"file starts with the {kind} signature"))
            return data, None, report
    head = data[:1 << 16]
    if b"\x00" in head or not head.isascii():
        i = next(i for i, b in enumerate(head) if b == 0 or b > 127)
        row = head[:i].count(b"\n") + 1
        report.add(make_problem(Reason.NOT_TEXT, source, f"byte 0x{head[i]:02x} at offset {i} is not ASCII text",
                                row=row, value=f"0x{head[i]:02x}"))
        return data, None, report
    end = head.find(b"\n")
    first = (head if end < 0 else head[:end]).decode("ascii").rstrip("\r")
    if "\r" in first:
        # old-Mac line endings: the whole file reads as one endless first row
        n = first.count("\r") + 1
        report.add(make_problem(Reason.LINE_ENDINGS, source,
                                f"rows end with a lone CR (old Mac line endings): {n - 1:,} CRs come before the first "
                                f"LF, the first row is {first.find(chr(13)):,} bytes long; convert the line endings "
                                f"(e.g. tr '\\r' '\\n')", row=1, value="CR"))
        return data, None, report
    layout = sniff(first)
    if layout is None:
        n = first.count(",") + 1
        report.add(make_problem(Reason.UNKNOWN_LAYOUT, source,
                                f"first row has {n} fields; known layouts: "
                                + ", ".join(f"{l.name} ({l.n_fields})" for l in LAYOUTS.values()),
                                row=1, value=n))
    return data, layout, report


def read_game_bytes(data: bytes, source: str, *, use_threads: bool = False, bad_name: str | None = None) -> GameFile:
    """Check, sniff, parse and validate one file's bytes. ``bad_name``: what is wrong with the
    file's name that ``source`` cannot show (a name that is not UTF-8, given escaped:
    ``pipeline.ingest.batchdir.utf8_problem``)."""
    sha = hashlib.sha256(data).hexdigest()
    size = len(data)
    info = parse_name(source)
    bad_name = bad_name or name_problem(source)
    if bad_name is not None:
        report = Report(source)
        report.add(make_problem(Reason.BAD_NAME, source, bad_name, value=Path(source).name))
        return GameFile(source, sha, size, report, name_info=info)
    body, layout, report = check_bytes(data, source)
    gf = GameFile(source, sha, size, report, name_info=info)
    if layout is None:
        return gf
    gf.layout = report.layout = layout.name
    if not body.isascii():
        i = next(i for i, b in enumerate(body) if b > 127 or b == 0)
        report.add(make_problem(Reason.NOT_TEXT, source, f"byte 0x{body[i]:02x} at offset {i} is not ASCII text",
                                row=body[:i].count(b"\n") + 1))
        return gf
    try:
        table, problems = layout.read(body, source, use_threads=use_threads)
    except ParseFailure as exc:
        report.add(exc.problem)
        return gf
    header = 1 if layout.header_allowed and layout.has_header(body[:200].decode("ascii", "replace")) else 0
    if table.num_rows == 0:
        # a header line alone (and blank lines): stored, it would be a game of 0 rows
        report.add(make_problem(Reason.EMPTY_FILE, source, f"file holds no data rows ({len(body):,} bytes: "
                                                           f"{'a header line' if header else 'blank lines'} and no data "
                                                           f"row; layout {layout.name})", row=header + 1))
        return gf
    for p in problems:
        report.add(p)
    for p in validate_table(table, source, carried=C_CARRIED if layout.name == "C" else None, row_offset=header):
        report.add(p)
    report.rows = table.num_rows
    gf.table = table
    gf.observer_unum = info.observer_unum or infer_observer(table)
    return gf


def read_game(path: str | Path, *, use_threads: bool = False, max_bytes: int = MAX_FILE_BYTES) -> GameFile:
    """Read one game file from disk (see ``read_game_bytes``). IO errors are reported, not
    raised; a file over ``max_bytes`` is reported ``too_large`` without being read."""
    from pipeline.ingest.batchdir import TooLarge, read_regular

    path = Path(path)
    try:
        data = read_regular(path, max_bytes)
    except TooLarge as exc:
        r = Report(str(path))
        r.add(make_problem(Reason.TOO_LARGE, str(path), f"file is {exc.size:,} bytes, over the cap of {exc.cap:,}",
                           value=exc.size))
        return GameFile(str(path), "", exc.size, r)
    except OSError as exc:
        r = Report(str(path))
        r.add(make_problem(Reason.IO_ERROR, str(path), f"cannot read: {exc}"))
        return GameFile(str(path), "", 0, r)
    return read_game_bytes(data, str(path), use_threads=use_threads)


def playon_sequences(cycles: np.ndarray) -> int:
    """Number of maximal runs of consecutive cycles (``pipeline.schema.sequence_ids``)."""
    return int(sequence_ids(cycles)[-1]) + 1 if len(cycles) else 0
