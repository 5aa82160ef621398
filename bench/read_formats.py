"""Reading speed of the layout readers against pyarrow's typed read of the same file.

    python bench/read_formats.py [--file F] [--repeat 5]

Everything runs on one core (CPU affinity pinned, readers single-threaded); times are CPU
seconds, best of ``--repeat``. The reference is ``pyarrow.csv.read_csv`` with explicit
float32 types for every field; the ratio ours/reference is the figure the foundation issue
asks for (goal: reference speed / ours >= 0.8). np.genfromtxt, which the paper's scripts
use, is timed once on the same bytes.
"""

from __future__ import annotations

import argparse
import io
import os
import time
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.csv as pacsv

from pipeline.formats import LAYOUTS
from pipeline.ingest.gamefile import read_game_bytes
from pipeline.ingest.validate import validate_table

REPO = Path(__file__).resolve().parent.parent
REAL = REPO.parent / "shared" / "data" / "real"
GOLDEN = REPO / "tests" / "data" / "golden" / "2026-12-12-10-30-15_9_E6000.csv"


def cpu(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def pyarrow_typed(data: bytes, n_fields: int) -> pa.Table:
    names = [f"f{i}" for i in range(n_fields)]
    return pacsv.read_csv(pa.py_buffer(data), read_options=pacsv.ReadOptions(column_names=names, use_threads=False),
                          convert_options=pacsv.ConvertOptions(column_types={n: pa.float32() for n in names}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--file", type=Path, default=None, help="a Layout A file (default: a real 10 MB file)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    path = args.file or (sorted(REAL.glob("*.csv"))[0] if REAL.exists() else GOLDEN)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    pa.set_cpu_count(1)
    pa.set_io_thread_count(1)
    data = path.read_bytes()
    mb = len(data) / 1e6
    table = read_game_bytes(data, path.name).table
    print(f"file {path.name}: {mb:.1f} MB, {table.num_rows} rows; one core, CPU seconds, best of {args.repeat}")

    ref = cpu(lambda: pyarrow_typed(data, 371), args.repeat)
    rows = [("pyarrow.csv.read_csv, explicit float32 (reference)", ref)]
    rows.append(("LayoutA.read (canonical table, cycle check)",
                 cpu(lambda: LAYOUTS["A"].read(data, path.name), args.repeat)))
    rows.append(("LayoutA.read + validate_table (canonical, checked)",
                 cpu(lambda: validate_table(LAYOUTS["A"].read(data, path.name)[0], path.name), args.repeat)))
    rows.append(("read_game_bytes A (sha256 + sniff + read + validate)",
                 cpu(lambda: read_game_bytes(data, path.name), args.repeat)))
    schema = {f"f{i}": pl.Float32 for i in range(370)}
    schema["f370"] = pl.String
    rows.append(("polars.read_csv, explicit schema",
                 cpu(lambda: pl.read_csv(data, has_header=False, schema=schema, null_values="nan"),
                     args.repeat)))
    for name in ("B", "C"):
        other = LAYOUTS[name].write(table)
        t = cpu(lambda: read_game_bytes(other, f"x_{name}.csv"), args.repeat)
        ref_other = cpu(lambda: pyarrow_typed(other, LAYOUTS[name].n_fields), args.repeat)
        rows.append((f"read_game_bytes {name} ({len(other) / 1e6:.1f} MB; its reference {ref_other:.3f} s)", t))
    t = time.process_time()
    np.genfromtxt(io.BytesIO(data), delimiter=",")
    rows.append(("np.genfromtxt (the paper's scripts), once", time.process_time() - t))

    print(f"{'reader':62s} {'CPU s':>7s} {'MB/CPU-s':>9s} {'ref/this':>9s}")
    for name, s in rows:
        print(f"{name:62s} {s:7.3f} {mb / s:9.1f} {ref / s:9.2f}")
    print(f"\ncanonical read (LayoutA.read) vs pyarrow typed read: {ref / rows[1][1]:.2f}x (goal >= 0.8)")
    print(f"read + validation: {ref / rows[2][1]:.2f}x; with sha256 and sniffing: {ref / rows[3][1]:.2f}x")
    print(f"np.genfromtxt is {rows[-1][1] / ref:.1f}x slower than the pyarrow typed read")


if __name__ == "__main__":
    main()
