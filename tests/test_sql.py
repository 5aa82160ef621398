"""The analysis queries (sql/analysis) on a real DuckDB file over real Parquet, against numpy; the
data dictionary in sync with the schema and the SQL."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from pipeline import warehouse as W
from pipeline.warehouse import queries
from pipeline.paths import REPO_ROOT
from tests.test_warehouse import lake_tables, make_lake

REQUIRED = {"pos_count_distribution", "noise_by_pos_count", "samples_per_pos_count", "sequence_lengths",
            "unknown_share"}


@pytest.fixture(scope="module")
def lake(tmp_path_factory):
    return make_lake(tmp_path_factory.mktemp("wh") / "warehouse", n_games=4)


@pytest.fixture(scope="module")
def answers(lake):
    con = W.open_warehouse(lake)
    out = {n: queries.run_query(con, queries.analysis_path(n).read_text()).to_pylist() for n in queries.analysis_names()}
    con.close()
    return out


def _f(t: pa.Table, c: str) -> np.ndarray:
    return t.column(c).cast(pa.float64()).fill_null(np.nan).to_numpy()


def test_every_required_analysis_exists_and_answers(answers):
    assert REQUIRED <= set(answers)
    assert all(answers[n] for n in REQUIRED)


def test_samples_per_pos_count_equals_numpy(lake, answers):
    pcs = np.concatenate([_f(t, "n_opp5_pos_count") for t in lake_tables(lake).values()])
    want = {("unknown" if np.isnan(v) else str(int(v))): int(n) for v, n in
            zip(*np.unique(np.where(np.isnan(pcs), -1, pcs), return_counts=True))}
    want = {("unknown" if k == "-1" else k): v for k, v in want.items()}
    got = {r["pos_count"]: r["samples"] for r in answers["samples_per_pos_count"]}
    assert got == want


def test_noise_surface_equals_numpy(lake, answers):
    err, pcs, dist = [], [], []
    for t in lake_tables(lake).values():
        ox, oy = _f(t, "a_tm9_x"), _f(t, "a_tm9_y")
        for u in range(1, 12):
            nx, ny, ax, ay = (_f(t, f"{w}_opp{u}_{f}") for w, f in (("n", "x"), ("n", "y"), ("a", "x"), ("a", "y")))
            err.append(np.hypot(nx - ax, ny - ay))
            pcs.append(_f(t, f"n_opp{u}_pos_count"))
            dist.append(np.hypot(ax - ox, ay - oy))
    err, pcs, dist = map(np.concatenate, (err, pcs, dist))
    ok = ~np.isnan(err)
    rows = {(r["pos_count"], r["distance_m"]): r for r in answers["noise_by_pos_count"] if r["team"] == "opponent"}
    for (p, d), r in rows.items():
        m = ok & (pcs == p) & (np.floor(np.floor(dist) / 5) * 5 == d)
        assert r["samples"] == m.sum(), (p, d)
        assert r["mean_error"] == pytest.approx(err[m].mean(), abs=2e-4), (p, d)
    assert sum(r["samples"] for r in rows.values()) == ok.sum()


def test_pos_count_distribution_shares(answers):
    groups = {}
    for r in answers["pos_count_distribution"]:
        groups.setdefault((r["batch_id"], r["object_class"], r["team"], r["distance_band"]), []).append(r["share"])
    assert all(abs(sum(v) - 1) < 1e-3 for v in groups.values())
    assert {k[2] for k in groups} == {"ball", "teammate", "opponent"}
    assert {k[3] for k in groups} <= {"0-3 m", "3-20 m", "20-40 m", "40+ m"}


def test_sequence_lengths_and_unknown_share(lake, answers):
    tables = lake_tables(lake)
    assert sum(r["rows"] for r in answers["sequence_lengths"]) == sum(t.num_rows for t in tables.values())
    got = {r["game_id"]: r["unknown_opponents_per_row"] for r in answers["unknown_share"]}
    for (b, g), t in tables.items():
        want = sum(t.column(f"n_opp{u}_x").null_count for u in range(1, 12)) / t.num_rows
        assert got[g] == pytest.approx(want, abs=1e-4)


def test_ss2d_sql_file_and_list(lake, tmp_path, capsys):
    from cli.main import main

    q = tmp_path / "q.sql"
    q.write_text("with\n\nfinal as (\n\n    select count(*) as n from stg_frames\n\n)\n\nselect * from final;\n")
    assert main(["sql", "--file", str(q), "--warehouse", str(lake.root), "--csv"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "n" and int(out[1]) == sum(t.num_rows for t in lake_tables(lake).values())
    assert main(["sql", "--list"]) == 0
    assert REQUIRED <= set(capsys.readouterr().out.split())


def test_data_dictionary_is_in_sync():
    r = subprocess.run([sys.executable, "-W", "ignore", str(REPO_ROOT / "scripts" / "gen_data_dictionary.py"),
                        "--check"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    text = (REPO_ROOT / "docs" / "data-dictionary.md").read_text()
    for name in ("stg_frames", "int_playon_sequences", "fct_windows", "int_observation_cells", "windows.parquet",
                 "n_opp11_body_count", "dist_opp5"):
        assert name in text


def test_duckdb_cli_answers_each_analysis_file(lake, answers):
    """`cd warehouse && duckdb ss2d.duckdb < ../sql/analysis/<name>.sql`, as users type it, gives
    the same rows as the library (the CLI is pinned with the library in pyproject.toml); run in
    the warehouse root: the views name their files relative to it (issue 17)."""
    import shutil

    cli = shutil.which("duckdb", path=str(Path(sys.executable).parent))
    assert cli, "the duckdb command-line tool is a project dependency (duckdb-cli)"
    for name in sorted(REQUIRED):
        sql = queries.analysis_path(name).read_text()
        r = subprocess.run([cli, "-readonly", "-csv", lake.database.name], input=sql, capture_output=True,
                           text=True, timeout=120, cwd=lake.root)
        assert r.returncode == 0 and not r.stderr.strip(), (name, r.stderr)
        lines = [line for line in r.stdout.splitlines() if line]
        assert len(lines) - 1 == len(answers[name]), name  # header + one line per row
