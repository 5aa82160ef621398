"""The retrain flow on a real (temporary) Prefect server: it promotes a better challenger and
keeps the champion against a worse one, and records every decision."""

from __future__ import annotations

import duckdb
import pytest
import torch

from pipeline.paths import Warehouse
from tests.helpers_snapshot import golden_pieces, ingest_files
from training.registry import Registry

torch.set_num_threads(1)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("wh")
    # 12 short games: 4 to train, 2 to validate, 6 to test (the rule needs MIN_TEST_GAMES)
    rows = ingest_files(golden_pieces(tmp_path_factory.mktemp("batch"), 12), root, "b1")
    gids = [r["game_id"] for r in rows]
    return root, {"method": "games", "validation_games": gids[4:6], "test_games": gids[6:]}


def test_retrain_promotes_better_and_keeps_worse(prefect_harness, ingested):
    from flows.retrain import retrain
    from training.challenge import DECISIONS_TABLE
    from training.promotion import MIN_TEST_GAMES

    root, split = ingested
    fast = dict(model="dnn1", lookback=5, epochs=4, max_minutes=1.0, split=split)
    untrained = {"lr": 0.0, "eval_batches": 2, "serve": "model"}  # served bare: far worse than last-seen

    first = retrain(warehouse_root=str(root), target="absolute", train_overrides=untrained, **fast)
    assert first["promoted"] and first["reason"] == "no champion yet"
    reg = Registry(Warehouse(root))
    assert reg.champion()["run_id"] == first["challenger"]

    snap = str(root / "snapshots" / first["snapshot_id"])  # built by the first run; reused to keep the test short
    better = retrain(warehouse_root=str(root), target="residual", train_overrides={"lr": 3e-3, "patience": 10},
                     snapshot=snap, **fast)
    assert better["promoted"], better
    assert better["challenger_mean_pc_ge3"] < better["champion_mean_pc_ge3"]
    assert reg.champion()["run_id"] == better["challenger"]
    assert better["onnx"]["ok"] and (reg.run_dir(better["challenger"]) / "model.onnx").exists()

    assert better["gain"]["lo"] > 0 and better["gain"]["games"] == better["test_games_scored"] >= MIN_TEST_GAMES
    assert all(r["ok"] is not False for r in better["never_worse"]), better["never_worse"]

    # the same recipe and seed again: an equal model, its gain is no more than noise -> kept
    same = retrain(warehouse_root=str(root), target="residual", train_overrides={"lr": 3e-3, "patience": 10},
                   snapshot=snap, **fast)
    assert not same["promoted"], same
    assert abs(same["gain"]["value"]) < 1e-6 and same["gain"]["lo"] <= 1e-6 and "inside the noise" in same["reason"]
    assert same["challenger_mean_pc_ge3"] == pytest.approx(same["champion_mean_pc_ge3"], rel=1e-6)  # float noise

    worse = retrain(warehouse_root=str(root), target="absolute", train_overrides=untrained, snapshot=snap, **fast)
    assert not worse["promoted"], worse
    assert worse["champion_after"] == better["challenger"] == reg.champion()["run_id"]

    assert [d["promoted"] for d in reg.decisions()] == [True, True, False, False]
    con = duckdb.connect(str(root / "ss2d.duckdb"), read_only=True)
    try:
        got = con.execute(f"select promoted from {DECISIONS_TABLE} order by decided_at").fetchall()
        n_metrics = con.execute("select count(distinct eval_id) from eval_metrics").fetchone()[0]
    finally:
        con.close()
    assert [g[0] for g in got] == [True, True, False, False] and n_metrics == 4


def test_retrain_never_decides_on_fewer_games_than_its_floors(prefect_harness, ingested, tmp_path):
    """The default split tops the hash up to the floors; a warehouse with fewer games, a split or
    a snapshot below them is refused in one line before any work (nothing built, trained or decided)."""
    from flows.retrain import retrain
    from pipeline.snapshot import open_snapshot
    from training.promotion import MIN_TEST_GAMES, RETRAIN_MIN_GAMES

    need = sum(RETRAIN_MIN_GAMES)
    fast = dict(model="dnn1", lookback=5, epochs=1, max_minutes=1.0, export_onnx=False,
                train_overrides={"eval_batches": 2})
    small = tmp_path / "small"
    ingest_files(golden_pieces(tmp_path / "few", need - 1), small, "b1")
    state = retrain(warehouse_root=str(small), return_state=True, **fast)
    assert state.is_failed() and "\n" not in state.message, state.message
    assert f"holds {need - 1} games, fewer than the {need} the split needs" in state.message, state.message
    assert not (small / "snapshots").exists() and Registry(Warehouse(small)).runs() == [] and Registry(Warehouse(small)).decisions() == []

    root, split = ingested  # a split below the floors: refused (a split may raise them, never lower them)
    short = {**split, "test_games": split["test_games"][:MIN_TEST_GAMES - 1]}
    state = retrain(warehouse_root=str(root), split=short, return_state=True, **fast)
    assert state.is_failed() and "below its minimum" in state.message and "short: test" in state.message, state.message

    enough = tmp_path / "enough"  # just enough games, the default split: the floors, then a decision
    ingest_files(golden_pieces(tmp_path / "all", need), enough, "b1")
    d = retrain(warehouse_root=str(enough), **fast)
    games = open_snapshot(enough / "snapshots" / d["snapshot_id"]).manifest.games
    assert [sum(g.split == s for g in games) for s in ("train", "validation", "test")] == list(RETRAIN_MIN_GAMES)
    assert d["promoted"] and d["test_games_scored"] == MIN_TEST_GAMES
    small_snap = tmp_path / "snap"  # a given snapshot below the floors: refused too
    from tests.helpers_snapshot import golden_snapshot

    snap = golden_snapshot(small_snap, lookbacks=(5,))
    state = retrain(warehouse_root=str(small_snap / "warehouse"), snapshot=str(snap), return_state=True, **fast)
    assert state.is_failed() and f"snapshot {snap.name} holds 4 games, fewer than the {need}" in state.message


def test_decide_rule_needs_the_whole_interval_above_the_bar():
    from training.challenge import decide_rule

    from training.promotion import MIN_TEST_GAMES

    n = MIN_TEST_GAMES
    assert decide_rule(1.0, None) == (True, "no champion yet")
    inside = {"value": 0.1, "lo": -0.01, "hi": 0.2, "games": n}
    above = {"value": 0.1, "lo": 0.02, "hi": 0.2, "games": n}
    assert not decide_rule(0.9, 1.0, gain=inside, games=n)[0]  # better on average, inside the noise
    assert decide_rule(0.9, 1.0, gain=above, games=n)[0]
    assert not decide_rule(0.9, 1.0, 0.05, gain=above, games=n)[0]  # above 0, not above 5 %
    assert not decide_rule(0.9, 1.0, gain=above, games=n - 1)[0]  # too few test games
    assert not decide_rule(0.9, 1.0, gain=None, games=n)[0]  # no interval: keep
    worse_bin = [{"pos_count_bin": "0", "diff": {"value": 0.2, "lo": 0.1, "hi": 0.3, "games": n}, "ok": False}]
    assert not decide_rule(0.9, 1.0, gain=above, games=n, never_worse=worse_bin)[0]
    assert not decide_rule(1.0, 1.0)[0]


def test_retrain_deployment_is_listed():
    from flows.deployments import DEPLOYMENTS, retrain_deployment
    from flows.retrain import DEFAULT_CRON

    assert retrain_deployment in DEPLOYMENTS
    d = retrain_deployment()
    assert d.name == "nightly" and d.schedules[0].schedule.cron == DEFAULT_CRON
