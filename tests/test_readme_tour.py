"""The README's tour works as typed (issue 18): its table is parsed, and each row's ``ss2d``
commands that run without a display, a server or a long training are run here, in the order a
new user would, on a small simulated batch in a temporary warehouse (``SS2D_WAREHOUSE``), each
through the CLI's own entry point (``cli.main.main``), checking exit 0 and the words a user
expects to see. Placeholders (``DIR``, ``FILE...``, ``S``, ``G``, ...) become this walk's paths
and ids, and the sizes shrink (``--games 1000`` -> 3 short games: one per split); nothing else
of a command changes.

The other rows are covered by their own tests (``COVERED_ELSEWHERE``); a row in neither list -
a new or reworded row - fails ``test_every_tour_row_is_walked_or_covered``.
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import shutil

import pytest

import flows.build_training  # noqa: F401 - Prefect's console handler bound at collection (see tests/regressions/conftest.py)
import flows.ingest  # noqa: F401
from pipeline.paths import REPO_ROOT

#: rows walked here, in walking order: the row's "I want to" text -> the words each of its
#: commands prints (one tuple per command, in the row's order)
WALKED = {
    "make a synthetic AutoTest batch": [("wrote 3 files",)],
    "look at match files (layout, rows, PlayOn sequences, unknown share, verdict)": [("layout", "verdict", "valid")],
    "compare its statistics with real games": [("real", "pos_count")],
    "ingest a batch in this process (progress bar, report)": [("# Ingest report: batch `batch`", "ingested")],
    "check a warehouse's files against its manifest (missing, damaged, orphaned)": [("matches its manifest",)],
    "ask the warehouse a question": [("pos_count_distribution", "noise_by_pos_count"), ("pos_count_distribution",),
                                     ("noise_by_pos_count", "wrote noise.png"), ("my: ",)],
    "build a training snapshot (features + window index + split manifest)": [("snapshot",)],
    "export a model for an agent (ONNX, onnxruntime on one thread; its latency: `bench/inference.py`)": [("onnx",)],
    "the same as header-only C++17 for a librcsc player (helios-base, Cyrus2DBase), no dependency; how to drop it in: "
    "[docs/agent.md](docs/agent.md); its latency: `bench/inference_cpp.py`; into helios-base: `agent/apply.sh`, "
    "checked in a real game by `bench/agent_online.py`": [("ss2d_denoiser.hpp", '"checked": true',
                                                                            '"ok": true')],
    "evaluate models and baselines (tables, intervals over test games, per-bin check against last-seen, figures, report)":
        [("last_seen", "kinematic", "mean pc>=3", "report")],
    "watch a model at work in Foxglove (its estimate, the noisy and the true position, the error over time)":
        [("scored cycles", "Foxglove layout for", "foxglove-layout.json", "my-layout.json"),
         ("predictions for Foxglove", "Foxglove layouts", "foxglove-layout.json")],
}
#: rows that need a server, a display, the Foxglove app or a long training: the tests that cover them
COVERED_ELSEWHERE = {
    "ingest through the served deployment (and retrain there: nightly, after each ingest of new games, or now)": "tests/test_deployment.py",
    "watch an ingest's Dask dashboard (127.0.0.1 only)": "tests/regressions/test_dask_dashboard.py",
    "train the default recipe (the one `bench/train_recipe.py` keeps honest), or one of the paper's nine models":
        "tests/test_train.py",
    "watch a game live in Foxglove (with a model's predictions), at any speed": "tests/test_replay.py",
    "retrain on a schedule, and when an ingest stores new games (one run at a time)": "tests/test_retrain.py",
}
#: the walk's sizes: three short games (one per split: train, validation, test) instead of a thousand
SCALE = {"--games 1000": "--games 3 --cycles 600"}


def tour_rows() -> list[tuple[str, list[str]]]:
    """(the "I want to" text, the ``ss2d`` commands of its command cell) per row of the README's
    tour table."""
    text = (REPO_ROOT / "README.md").read_text()
    section = text.split("## A tour", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        if len(cells) != 2 or cells[0] in ("I want to", "---") or set(cells[0]) <= {"-"}:
            continue
        rows.append((cells[0], [c for c in re.findall(r"`([^`]+)`", cells[1]) if c.startswith("ss2d ")]))
    return rows


def test_every_tour_row_is_walked_or_covered():
    rows = [want for want, _ in tour_rows()]
    assert len(rows) >= 10 and len(rows) == len(set(rows))
    missing = [r for r in rows if r not in WALKED and r not in COVERED_ELSEWHERE]
    assert not missing, f"tour rows neither walked here nor covered elsewhere: {missing}"
    assert not set(WALKED) & set(COVERED_ELSEWHERE)
    assert set(WALKED) | set(COVERED_ELSEWHERE) == set(rows), "a listed row is no longer in the README"
    for path in COVERED_ELSEWHERE.values():
        assert (REPO_ROOT / path).is_file(), path
    commands = dict(tour_rows())
    for want, words in WALKED.items():  # one list of expected words per command of the row
        assert len(words) == len(commands[want]) > 0, want


def _ss2d(argv: list[str]) -> tuple[int, str]:
    """One command through the CLI's entry point; (exit code, stdout + stderr)."""
    from cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, out.getvalue() + err.getvalue()


def test_walk_the_tour(prefect_harness, tmp_path, monkeypatch, golden_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SS2D_WAREHOUSE", str(tmp_path / "wh"))
    real = tmp_path / "real"
    real.mkdir()
    shutil.copy(golden_path, real / golden_path.name)
    (tmp_path / "my.sql").write_text("select count(*) as frames from stg_frames;\n")
    values: dict[str, str] = {"DIR": "batch", "REALDIR": str(real)}

    def expand(command: str) -> list[str]:
        for a, b in SCALE.items():
            command = command.replace(a, b)
        argv = []
        for tok in shlex.split(command)[1:]:  # without "ss2d"
            if tok == "FILE...":
                argv += sorted(str(p) for p in (tmp_path / "batch").glob("*.csv"))
            else:
                argv.append(values.get(tok, tok))
        return argv

    rows = dict(tour_rows())
    for want, words in WALKED.items():
        if want.startswith("export a model"):
            _a_champion(tmp_path, values)
        for command, expect in zip(rows[want], words):
            argv = expand(command)
            rc, out = _ss2d(argv)
            assert rc == 0, f"{command!r} ({argv}) exited {rc}:\n{out[-3000:]}"
            for w in expect:
                assert w in out, f"{command!r}: {w!r} not in its output:\n{out[-3000:]}"
        if want.startswith("ingest a batch"):
            values["G"] = _a_game(tmp_path)
        if want.startswith("build a training snapshot"):
            values["S"] = _latest_snapshot(tmp_path)
    assert (tmp_path / "noise.png").stat().st_size > 0 and (tmp_path / "my-layout.json").is_file()


def _a_game(tmp_path) -> str:
    from pipeline.warehouse import db
    from pipeline.ingest import manifest
    from pipeline.paths import Warehouse

    con = db.connect(Warehouse(tmp_path / "wh"), read_only=True)
    try:
        return con.execute(f"select min(game_id) from {manifest.MANIFEST_TABLE} where list_contains(?, status)",
                           [list(manifest.STORED_STATUSES)]).fetchone()[0]
    finally:
        con.close()


def _latest_snapshot(tmp_path) -> str:
    from pipeline.paths import Warehouse

    snaps = sorted((p for p in Warehouse(tmp_path / "wh").root.joinpath("snapshots").iterdir() if p.is_dir()),
                   key=lambda p: p.stat().st_mtime)
    assert snaps, "build-training wrote no snapshot"
    return snaps[-1].name


def _a_champion(tmp_path, values) -> None:
    """The rows after training need a champion; a one-epoch model stands in for the tour's
    training (the train row's own test is tests/test_train.py), promoted with ``ss2d models promote``."""
    from training.train import TrainConfig, train

    run = train(TrainConfig(snapshot=str(tmp_path / "wh" / "snapshots" / values["S"]), model="dnn1", lookback=5,
                            epochs=1, eval_batches=2, warehouse=str(tmp_path / "wh"), progress=False, num_threads=1))
    rc, out = _ss2d(["models", "promote", run.run_id])
    assert rc == 0, out
    values["RUN_ID"] = run.run_id


@pytest.mark.parametrize("want", list(COVERED_ELSEWHERE))
def test_covered_rows_name_a_test_that_runs_their_command(want):
    """The test file a covered row points to exercises that row's command (its subcommand or
    deployment appears in it)."""
    rows = dict(tour_rows())
    text = (REPO_ROOT / COVERED_ELSEWHERE[want]).read_text()
    cell_words = {"ingest through the served deployment (and retrain there: nightly, after each ingest of new games, or now)": ["ingest/batch"],
                  "retrain on a schedule, and when an ingest stores new games (one run at a time)": ["retrain"]}
    needles = cell_words.get(want) or sorted({shlex.split(c)[1] for c in rows[want]})
    assert any(n in text for n in needles), (want, needles)
