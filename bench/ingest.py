"""Benchmark: end-to-end ingest of a batch versus a plain ``polars.read_csv`` with an explicit
schema over the same files, in the same run.

    python bench/ingest.py BATCH_DIR [--workers 2] [--no-mcap] [--compression snappy] [--repeat 3]
    python bench/ingest.py BATCH_DIR --no-flow --interleave 5 [--no-mcap]   # the steadiest ratio
    python bench/ingest.py BATCH_DIR --no-flow --parquet-variants   # Parquet write options compared
    python bench/ingest.py --make 30 --out /tmp/bench-batch --real DIR   # a batch from the real files in DIR

Three measurements:

1. *plain*: ``polars.read_csv(schema=...)`` of every file, in this process (CPU seconds), and
   the same in a child process with ``POLARS_MAX_THREADS=1`` (the stricter floor: polars'
   own threads cost CPU too, and an ingest worker parses on one thread).
2. *pipeline*: ``pipeline.ingest.worker.ingest_file`` of every file in this process, serially
   (sha256, sniff, parse, validate, Parquet, MCAP) - the per-file CPU the goal is about,
   split into its stages on the first file.
3. *flow*: the ``ingest`` Prefect flow on a Dask LocalCluster (``--workers``), for wall time,
   throughput, orchestration share and peak worker memory. Set ``PREFECT_API_URL`` to a running
   server (``ss2d server start``) or Prefect starts a throw-away one (10-30 s, not counted).

Goals (docs/performance.md, "Ingest"): pipeline CPU <= 2x plain with MCAP, <= 1.3x without; peak RSS per
worker < 1.5 GB and flat in the number of files; orchestration < 5 % of the CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")

#: The issue's goals: ingest CPU at most this many times the plain parse's.
GOALS = {"mcap": 2.0, "no_mcap": 1.3}
#: ``--scene-every`` (default ``pipeline.archive.SCENE_EVERY``), set by ``main``
SCENE_EVERY = None


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def make_batch(out: Path, n: int, real: Path, seed: int = 0) -> Path:
    """``n`` files: copies of the real Layout A files, each with a few rows dropped and one
    value nudged, so that every sha256 differs; ``real`` is the folder of real match CSV files."""
    rng = random.Random(seed)
    out.mkdir(parents=True, exist_ok=True)
    sources = sorted(real.glob("*.csv"))
    if not sources:
        raise SystemExit(f"--real {real}: no match CSV files there")
    texts = [s.read_text().splitlines() for s in sources]
    for i in range(n):
        lines = list(texts[i % len(texts)])
        lines = lines[: len(lines) - rng.randint(0, 50)]
        r = rng.randrange(len(lines))
        f = lines[r].split(",")
        f[1] = f[1] if f[1] == "nan" else f"{float(f[1]) + 0.001 * (i + 1):g}"
        lines[r] = ",".join(f)
        (out / f"2026-12-12-{10 + i // 3600:02d}-{i // 60 % 60:02d}-{i % 60:02d}_9_E{6000 + i}.csv").write_text(
            "\n".join(lines) + "\n")
    return out


def polars_schema():
    import polars as pl

    from pipeline.formats import LAYOUTS

    m = {"int32": pl.Int32, "int16": pl.Int16, "float": pl.Float32}
    return {c.name: m.get(str(c.type), pl.String) for c in LAYOUTS["A"].file_columns}


def goal_for(mcap: bool) -> float:
    return GOALS["mcap" if mcap else "no_mcap"]


def plain_read(path: Path, sch: dict):
    """The reference: a plain ``polars.read_csv`` with an explicit schema."""
    import polars as pl

    return pl.read_csv(path, has_header=False, schema=sch, null_values=["nan"])


def plain_parse(files: list[Path]) -> dict:
    sch = polars_schema()
    c0, t0 = cpu(), time.perf_counter()
    rows = 0
    for f in files:
        rows += plain_read(f, sch).height
    return {"cpu_s": cpu() - c0, "wall_s": time.perf_counter() - t0, "rows": rows}


def plain_parse_one_thread(files: list[Path]) -> dict:
    """``plain_parse`` with polars' thread pool at one thread (it is sized at import, so in a
    child process): the stricter floor, since an ingest worker parses on one thread."""
    import subprocess

    env = {**os.environ, "POLARS_MAX_THREADS": "1"}
    out = subprocess.run([sys.executable, __file__, "--plain-only", *map(str, files)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def stages(path: Path, *, mcap: bool, compression: str) -> dict:
    """CPU of each stage on one file (best of 3)."""
    import hashlib

    from pipeline import archive, lake
    from pipeline.ingest.gamefile import read_game_bytes
    from pipeline.paths import Warehouse

    data = path.read_bytes()
    tmp = Path(tempfile.mkdtemp(prefix="bench-stage-"))
    wh = Warehouse(tmp)
    best: dict[str, float] = {}

    def t(name, fn):
        c = cpu()
        r = fn()
        best[name] = min(best.get(name, 1e9), cpu() - c)
        return r

    for _ in range(3):
        t("sha256", lambda: hashlib.sha256(data).hexdigest())
        gf = t("parse+validate", lambda: read_game_bytes(data, str(path)))
        t("parquet", lambda: lake.write_frames(gf.table, wh, "b", gf.game_id, {"sha256": gf.sha256},
                                               compression=compression))
        if mcap:
            t("mcap worlds", lambda: archive.write_archive(gf.table, tmp / "w.mcap", {}, scene=False))
            t("mcap worlds+scene", lambda: archive.write_archive(gf.table, tmp / "s.mcap", {}, scene=True,
                                                                scene_every=SCENE_EVERY))
            t("mcap worlds+scene every cycle", lambda: archive.write_archive(gf.table, tmp / "s1.mcap", {}, scene=True,
                                                                            scene_every=1))
    shutil.rmtree(tmp, ignore_errors=True)
    return {k: round(v, 4) for k, v in best.items()}


def parquet_variants(path: Path) -> dict:
    """CPU-s and bytes of Parquet write options on one file's table (best of 5): why
    ``pipeline.lake`` writes what it writes."""
    import pyarrow.parquet as pq
    import polars as pl

    from pipeline.ingest.gamefile import read_game

    t = read_game(path).table
    tmp = Path(tempfile.mkdtemp(prefix="bench-pq-")) / "t.parquet"
    base = {"row_group_size": 8192, "use_dictionary": False}
    variants = {
        "snappy, stats all columns (before)": lambda: pq.write_table(t, tmp, compression="snappy", **base,
                                                                     write_statistics=True),
        "snappy, stats cycle only (current)": lambda: pq.write_table(t, tmp, compression="snappy", **base,
                                                                     write_statistics=["cycle"]),
        "snappy, no stats": lambda: pq.write_table(t, tmp, compression="snappy", **base, write_statistics=False),
        "snappy, dictionary on": lambda: pq.write_table(t, tmp, compression="snappy", row_group_size=8192,
                                                        write_statistics=["cycle"]),
        "snappy, one row group of 1M rows": lambda: pq.write_table(t, tmp, compression="snappy",
                                                                   row_group_size=1 << 20, use_dictionary=False,
                                                                   write_statistics=["cycle"]),
        "lz4": lambda: pq.write_table(t, tmp, compression="lz4", **base, write_statistics=["cycle"]),
        "none": lambda: pq.write_table(t, tmp, compression="none", **base, write_statistics=["cycle"]),
        "zstd 1": lambda: pq.write_table(t, tmp, compression="zstd", compression_level=1, **base,
                                         write_statistics=["cycle"]),
        "polars write_parquet snappy (incl. from_arrow)": lambda: pl.from_arrow(t).write_parquet(
            tmp, compression="snappy", statistics=False),
        "polars write_parquet lz4 (incl. from_arrow)": lambda: pl.from_arrow(t).write_parquet(
            tmp, compression="lz4", statistics=False),
    }
    out = {}
    for name, fn in variants.items():
        best = 1e9
        for _ in range(5):
            c = cpu()
            fn()
            best = min(best, cpu() - c)
        out[name] = {"cpu_s": round(best, 4), "mb": round(tmp.stat().st_size / 1e6, 2)}
    shutil.rmtree(tmp.parent, ignore_errors=True)
    return out


def pipeline_serial(files: list[Path], *, mcap: bool, compression: str) -> dict:
    from pipeline.ingest.worker import ingest_file
    from pipeline.paths import Warehouse

    tmp = Path(tempfile.mkdtemp(prefix="bench-serial-"))
    c0, t0 = cpu(), time.perf_counter()
    res = [ingest_file(str(f), "bench", Warehouse(tmp), None, mcap=mcap, compression=compression, scene_every=SCENE_EVERY)
           for f in files]
    out = {"cpu_s": cpu() - c0, "wall_s": time.perf_counter() - t0, "rows": sum(r["rows"] or 0 for r in res),
           "statuses": sorted({r["status"] for r in res}),
           "parquet_bytes": sum(r["parquet_bytes"] or 0 for r in res),
           "mcap_bytes": sum(r["mcap_bytes"] or 0 for r in res)}
    shutil.rmtree(tmp, ignore_errors=True)
    return out


def flow_run(batch: Path, *, workers: int, mcap: bool, compression: str) -> dict:
    from flows.ingest import ingest

    tmp = Path(tempfile.mkdtemp(prefix="bench-flow-"))
    c0, t0 = cpu(), time.perf_counter()
    try:
        rep = ingest(batch_dir=str(batch), warehouse_root=str(tmp), workers=workers, mcap=mcap,
                     compression=compression, scene_every=SCENE_EVERY, progress=False)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    keys = ("files_seen", "counts", "rows", "bytes_in", "bytes_out", "parquet_bytes", "mcap_bytes", "wall_s",
            "throughput_mb_s", "files_per_s", "worker_cpu_s", "orchestration_cpu_s", "orchestration_share",
            "peak_worker_rss_mb", "worker_processes")
    out = {k: rep[k] for k in keys}
    # the whole call in this process (the report's orchestration CPU ends before publish_report,
    # which refreshes the derived layers: report["derived"])
    out.update(process_cpu_s=cpu() - c0, process_wall_s=time.perf_counter() - t0, derived=rep.get("derived"))
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    global SCENE_EVERY
    from pipeline import archive

    SCENE_EVERY = archive.SCENE_EVERY
    if argv[:1] == ["--interleaved-child"]:  # the child of interleaved_comparison
        n, m, comp, every, *files = argv[1:]
        SCENE_EVERY = int(every)
        paths = [Path(f) for f in files]
        interleaved(paths[:1], 1, mcap=m == "1", compression=comp)
        print(json.dumps(interleaved(paths, int(n), mcap=m == "1", compression=comp)))
        return 0
    if argv[:1] == ["--plain-only"]:  # the child of plain_parse_one_thread
        files = [Path(f) for f in argv[1:]]
        plain_parse(files[:1])
        print(json.dumps(plain_parse(files)))
        return 0
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("batch_dir", nargs="?", help="batch directory (default: --make into --out)")
    ap.add_argument("--make", type=int, default=0, help="generate a batch of N files from the real ones")
    ap.add_argument("--out", default=None, help="where --make writes (default a temporary directory)")
    ap.add_argument("--real", type=Path, default=os.environ.get("SS2D_REAL_DATA"),
                    help="folder of real match CSV files --make copies (default $SS2D_REAL_DATA)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-mcap", action="store_true")
    ap.add_argument("--compression", default=None, choices=["snappy", "zstd"])
    ap.add_argument("--scene-every", type=int, default=None, help="scene message every K cycles (default: the pipeline's)")
    ap.add_argument("--no-flow", action="store_true", help="skip the Prefect/Dask run")
    ap.add_argument("--no-serial", action="store_true", help="only the Prefect/Dask run")
    ap.add_argument("--serial-files", type=int, default=12, help="files for the serial CPU comparison")
    ap.add_argument("--repeat", type=int, default=1, help="repeat the serial comparison (noisy machine)")
    ap.add_argument("--interleave", type=int, default=0,
                    help="instead: each file N times, plain and ingest alternating, least CPU per file")
    ap.add_argument("--parquet-variants", action="store_true", help="also compare Parquet write options")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    a = ap.parse_args(argv)

    from pipeline import lake

    compression = a.compression or lake.COMPRESSION
    SCENE_EVERY = a.scene_every or SCENE_EVERY
    mcap = not a.no_mcap
    made = None
    if a.batch_dir:
        batch = Path(a.batch_dir)
    else:
        made = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench-batch-"))
        if a.real is None:
            ap.error("--make needs the real files: --real DIR (or $SS2D_REAL_DATA)")
        batch = make_batch(made, a.make or 12, Path(a.real))
    files = sorted(p for p in batch.iterdir() if p.is_file())
    sample = files[: a.serial_files]
    print(f"batch {batch}: {len(files)} files, {sum(f.stat().st_size for f in files) / 1e6:.0f} MB; "
          f"mcap={mcap} compression={compression}", flush=True)

    out = {"files": len(files), "mcap": mcap, "compression": compression}
    if a.interleave and not a.no_serial:
        out["interleaved"] = interleaved_comparison(sample, a.interleave, mcap=mcap, compression=compression)
    elif not a.no_serial:
        runs = [serial_comparison(sample, mcap=mcap, compression=compression) for _ in range(a.repeat)]
        out.update(runs[-1])
        if a.repeat > 1:
            # the machine may be shared: the least CPU each side took over the runs is the
            # steadiest figure (noise only ever adds), the median ratio the second one
            least = min(r["pipeline"]["cpu_s"] for r in runs)
            for key, ref, label in (("ratio_cpu", "plain", "plain"),
                                    ("ratio_cpu_1thread", "plain_1thread", "one-thread plain")):
                ratios = sorted(r[key] for r in runs)
                best = least / min(r[ref]["cpu_s"] for r in runs)
                out[key + "_runs"], out[key + "_best"] = ratios, best
                print(f"ratio to {label} over {a.repeat} runs: {ratios[0]:.2f}-{ratios[-1]:.2f}x "
                      f"(median {ratios[len(ratios) // 2]:.2f}x); least CPU of each side: {best:.2f}x")
    if a.parquet_variants:
        out["parquet_variants"] = parquet_variants(sample[0])
        for k, v in out["parquet_variants"].items():
            print(f"parquet {k:48s} {v['cpu_s']:.4f} CPU-s {v['mb']:.2f} MB")
    if not a.no_flow:
        fl = flow_run(batch, workers=a.workers, mcap=mcap, compression=compression)
        out["flow"] = fl
        print(f"flow ({a.workers} workers): {fl['files_seen']} files in {fl['wall_s']:.1f} s "
              f"({fl['throughput_mb_s']:.1f} MB/s, {fl['files_per_s']:.2f} files/s); worker CPU "
              f"{fl['worker_cpu_s']:.1f} s, orchestration CPU {fl['orchestration_cpu_s']:.1f} s "
              f"({100 * fl['orchestration_share']:.1f} %), peak worker RSS {fl['peak_worker_rss_mb']:.0f} MB")
        print(f"  this process, the whole flow call (Prefect included): CPU {fl['process_cpu_s']:.1f} s, wall "
              f"{fl['process_wall_s']:.1f} s; derived refresh: {fl['derived']}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=str))
    return 0


def interleaved(files: list[Path], n: int, *, mcap: bool, compression: str) -> dict:
    """Each file ``n`` times, plain parse and ingest alternating; per side the sum over files
    of each file's least CPU. On a shared machine noise only ever adds CPU, so the least of
    several tries is the steadiest estimate, and alternating exposes both sides to the same
    conditions."""
    from pipeline.ingest.worker import ingest_file
    from pipeline.paths import Warehouse

    sch = polars_schema()
    plain = {f: [] for f in files}
    ingest = {f: [] for f in files}
    for rep in range(n):
        tmp = Path(tempfile.mkdtemp(prefix="bench-il-"))  # fresh outputs: no rename over a file
        for f in files:
            c = cpu()
            plain_read(f, sch)
            plain[f].append(cpu() - c)
            c = cpu()
            ingest_file(str(f), "bench", Warehouse(tmp), None, mcap=mcap, compression=compression, scene_every=SCENE_EVERY)
            ingest[f].append(cpu() - c)
        shutil.rmtree(tmp, ignore_errors=True)
    p, i = sum(min(v) for v in plain.values()), sum(min(v) for v in ingest.values())
    return {"tries": n, "plain_cpu_s": p, "ingest_cpu_s": i, "ratio": i / p,
            "plain_median_s": sum(sorted(v)[len(v) // 2] for v in plain.values()),
            "ingest_median_s": sum(sorted(v)[len(v) // 2] for v in ingest.values())}


def interleaved_comparison(sample: list[Path], n: int, *, mcap: bool, compression: str) -> dict:
    """``interleaved`` here (polars with its default threads) and in a child process with one
    polars thread."""
    import subprocess

    # warm up imports and caches on one file so that neither side pays them
    interleaved(sample[:1], 1, mcap=mcap, compression=compression)
    here = interleaved(sample, n, mcap=mcap, compression=compression)
    env = {**os.environ, "POLARS_MAX_THREADS": "1"}
    args = [sys.executable, __file__, "--interleaved-child", str(n), "1" if mcap else "0", compression,
            str(SCENE_EVERY), *map(str, sample)]
    one = json.loads(subprocess.run(args, env=env, check=True, capture_output=True, text=True)
                     .stdout.strip().splitlines()[-1])
    goal = goal_for(mcap)
    for label, r in (("polars, default threads", here), ("polars, one thread", one)):
        print(f"interleaved x{n}, least CPU per file, {label}: plain {r['plain_cpu_s']:.3f} CPU-s, ingest "
              f"{r['ingest_cpu_s']:.3f} CPU-s -> {r['ratio']:.2f}x (medians: "
              f"{r['ingest_median_s'] / r['plain_median_s']:.2f}x; goal {goal}x)", flush=True)
    return {"default_threads": here, "one_thread": one}


def serial_comparison(sample: list[Path], *, mcap: bool, compression: str) -> dict:
    # warm up imports and caches on one file so that neither side pays them
    plain_parse(sample[:1])
    pipeline_serial(sample[:1], mcap=mcap, compression=compression)
    plain = plain_parse(sample)
    plain1 = plain_parse_one_thread(sample)
    serial = pipeline_serial(sample, mcap=mcap, compression=compression)
    stage = stages(sample[0], mcap=mcap, compression=compression)
    out = {"serial_files": len(sample), "plain": plain, "plain_1thread": plain1, "pipeline": serial,
           "ratio_cpu": serial["cpu_s"] / plain["cpu_s"], "ratio_cpu_1thread": serial["cpu_s"] / plain1["cpu_s"],
           "stages": stage}
    mb = sum(f.stat().st_size for f in sample) / 1e6
    for label, p in (("plain polars.read_csv", plain), ("same, 1 polars thread", plain1)):
        print(f"{label:22s}: {p['cpu_s']:.2f} CPU-s for {len(sample)} files "
              f"({mb / p['cpu_s']:.0f} MB/CPU-s, {1000 * p['cpu_s'] / mb:.1f} CPU-s/GB), {p['rows']} rows")
    print(f"pipeline ingest_file  : {serial['cpu_s']:.2f} CPU-s ({mb / serial['cpu_s']:.0f} MB/CPU-s), "
          f"{serial['rows']} rows -> ratio {out['ratio_cpu']:.2f}x, {out['ratio_cpu_1thread']:.2f}x to one "
          f"thread (goal {goal_for(mcap)}x)")
    print("stages on one file (CPU-s, best of 3): " + ", ".join(f"{k} {v}" for k, v in stage.items()))
    print(f"output: Parquet {serial['parquet_bytes'] / 1e6:.1f} MB, MCAP {serial['mcap_bytes'] / 1e6:.1f} MB "
          f"for {mb:.0f} MB of CSV", flush=True)
    return out


if __name__ == "__main__":  # the guard matters: the flow starts a Dask process pool
    sys.exit(main())
