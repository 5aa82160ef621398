"""The simulator: determinism, Layout A bytes, validity, names, physics and statistics sanity."""

from __future__ import annotations

import re

import numpy as np
import pytest

from pipeline import schema
from pipeline.formats import from_columns
from pipeline.ingest.gamefile import NAME_RE, parse_name, read_game, read_game_bytes
from pipeline.simulate import constants as K
from pipeline.simulate.batch import simulate_batch
from pipeline.simulate.game import GameSpec, simulate_game
from pipeline.simulate.match import simulate_match
from pipeline.simulate.observer import quantize_distance
from pipeline.simulate.profile import sequence_lengths, summary, table_stats

SHORT = 700  # cycles: a few sequences, well under a second


def _bytes(seed, index, **kw):
    s = simulate_game(seed, index, None, n_cycles=kw.pop("n_cycles", SHORT), **kw)
    return [f["data"] for f in s["files"]], s


@pytest.fixture(scope="module")
def full_game():
    """One full 6000-cycle match as the observer 9 wrote it (about 3 s)."""
    (data,), s = _bytes(11, 0, n_cycles=schema.CYCLES_PER_MATCH)
    gf = read_game_bytes(data, s["files"][0]["name"])
    return data, gf


def test_same_seed_same_bytes_and_seeds_differ():
    a, _ = _bytes(5, 1)
    b, _ = _bytes(5, 1)
    assert a == b
    assert _bytes(6, 1)[0] != a
    assert _bytes(5, 2)[0] != a


def test_a_writer_does_not_change_another_writers_file():
    (only9,), _ = _bytes(5, 3, writers=(9,))
    (w9, w5), _ = _bytes(5, 3, writers=(9, 5))
    assert only9 == w9
    assert w5 != w9


def test_batch_in_worker_processes_equals_serial(tmp_path):
    serial = simulate_batch(2, tmp_path / "a", seed=4, workers=1, n_cycles=400)
    parallel = simulate_batch(2, tmp_path / "b", seed=4, workers=2, n_cycles=400)
    names = [f["name"] for s in serial for f in s["files"]]
    assert names == [f["name"] for s in parallel for f in s["files"]]
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes()


def test_batch_outlasting_worker_recycling_completes(tmp_path):
    """Regression: workers retired after ``recycle_after`` games must be replaced (a batch of
    more games than workers x recycle_after used to hang on Python 3.11)."""
    import threading

    from pipeline.simulate.batch import iter_batch

    out: list[dict] = []
    t = threading.Thread(target=lambda: out.extend(iter_batch(8, tmp_path, seed=6, workers=2, n_cycles=200,
                                                              recycle_after=3)), daemon=True)
    t.start()
    t.join(timeout=240)
    assert not t.is_alive(), "batch hung after the workers were recycled"
    assert [s["index"] for s in out] == list(range(8))
    assert len(list(tmp_path.glob("*.csv"))) == 8


def test_files_pass_validation_as_layout_a(tmp_path):
    s = simulate_game(2, 0, tmp_path, writers=(9, 5), n_cycles=SHORT)
    for f in s["files"]:
        gf = read_game(f["path"])
        assert gf.ok, gf.report.summary()
        assert gf.layout == "A"
        assert gf.report.problems == []
        assert gf.table.num_rows == s["rows"]
        assert gf.observer_unum == f["unum"]


def test_names_follow_autotest(tmp_path):
    out = simulate_batch(3, tmp_path, seed=9, workers=1, writers=(9, 5), n_cycles=300, servers=2)
    names = [f["name"] for s in out for f in s["files"]]
    assert len(set(names)) == len(names) == 6
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)
    for s in out:
        for f in s["files"]:
            assert NAME_RE.match(f["name"])
            info = parse_name(f["name"])
            assert info.observer_unum == f["unum"]
            assert info.server_port == K.BASE_PORT + K.PORT_STEP * (s["index"] % 2)
    # games on one server follow each other in time
    assert GameSpec(9, 2, 2).kickoff() > GameSpec(9, 0, 2).kickoff()


def test_layout_a_bytes():
    (data,), s = _bytes(3, 0)
    text = data.decode("ascii")
    assert text.endswith("\n")
    lines = text.splitlines()
    assert len(lines) == s["rows"]
    token = re.compile(r"^(-?\d+(\.\d+)?(e[-+]\d\d)?|nan)$")
    nan_block = False
    for line in lines:
        f = line.split(",")
        assert len(f) == 371 and f[-1] == ""
        assert f[0] == f[185] and f[0].isdigit()
        for t in f[:-1]:
            assert token.match(t), t
            digits = re.sub(r"e.*$", "", t).replace("-", "").replace(".", "").lstrip("0")
            assert len(digits) <= 6, t
        # an object the world model does not hold is 8 literal nan fields
        for o in range(23):
            blk = f[1 + 8 * o: 9 + 8 * o]
            if "nan" in blk:
                assert blk == ["nan"] * 8
                nan_block = True
        assert "nan" not in f[185:370]  # the accurate block is complete
    assert nan_block


def test_too_short_a_match_is_refused():
    with pytest.raises(ValueError, match="at least"):
        simulate_game(1, 0, None, n_cycles=K.MIN_CYCLES - 1)
    s = simulate_game(1, 0, None, n_cycles=K.MIN_CYCLES)
    assert s["rows"] > 0


def test_only_playon_rows_with_gaps():
    tr = simulate_match(np.random.default_rng(0), n_cycles=1500)
    cycles = tr.cycles[tr.playon]
    assert (np.diff(cycles) > 0).all()
    assert cycles[0] > 10  # the kick-off is not PlayOn
    assert len(sequence_lengths(cycles)) >= 3
    assert 0.6 < tr.playon.mean() < 0.95


def test_physics_respects_speed_caps():
    tr = simulate_match(np.random.default_rng(1), n_cycles=1500)
    play = tr.playon[1:] & tr.playon[:-1]
    step = np.hypot(*np.diff(tr.ppos, axis=0).transpose(2, 0, 1))[play]
    assert step.max() <= schema.PLAYER_SPEED_MAX * (1 + K.PLAYER_RAND * np.sqrt(2)) + 1e-9
    v = np.hypot(tr.pvel[..., 0], tr.pvel[..., 1])
    assert v.max() <= schema.PLAYER_SPEED_MAX * schema.PLAYER_DECAY * (1 + K.PLAYER_RAND * np.sqrt(2)) + 1e-9
    bstep = np.hypot(*np.diff(tr.bpos, axis=0).T)[play]
    assert bstep.max() <= schema.BALL_SPEED_MAX * (1 + K.BALL_RAND * np.sqrt(2)) + 1e-9
    # a free ball decays by ball_decay per cycle
    bv = np.hypot(tr.bvel[:, 0], tr.bvel[:, 1])
    assert bv.max() <= schema.BALL_SPEED_MAX * schema.BALL_DECAY * (1 + K.BALL_RAND * np.sqrt(2)) + 1e-9
    assert step.mean() > 0.1  # players do move


def test_quantised_distance():
    d = np.array([0.5, 3.0, 12.34, 27.0, 55.5])
    q = quantize_distance(d)
    expected = np.rint(np.exp(np.rint(np.log(d) / 0.1) * 0.1) / 0.1) * 0.1
    assert np.allclose(q, expected)
    rel = np.abs(quantize_distance(np.linspace(5, 60, 500)) / np.linspace(5, 60, 500) - 1)
    assert rel.max() < 0.06 and rel.mean() > 0.01


def test_profile_counts_on_a_known_table():
    n = 6
    cols = {"cycle": np.array([1, 2, 3, 7, 8, 20], dtype=float)}
    for u in range(1, 12):
        cols[f"n_opp{u}_pos_count"] = np.full(n, float(u % 3))
        cols[f"n_opp{u}_x"] = np.full(n, 1.0 + (u % 3))  # error = pos_count + 1 m on x
        cols[f"n_opp{u}_y"] = np.zeros(n)
        cols[f"a_opp{u}_x"] = np.zeros(n)
        cols[f"a_opp{u}_y"] = np.zeros(n)
    cols["n_opp11_pos_count"][:] = np.nan
    cols["n_opp11_x"][:] = np.nan
    cols["n_opp11_y"][:] = np.nan
    st = summary(table_stats(from_columns(cols, n)))
    assert list(sequence_lengths(cols["cycle"])) == [3, 2, 1]
    assert st["PlayOn sequences per game"] == 3
    # unums 3, 6, 9 -> 0; 1, 4, 7, 10 -> 1; 2, 5, 8 -> 2 (11 unknown)
    assert st["opp pos_count 0 share %"] == pytest.approx(300 / 11)
    assert st["opp pos_count 1 share %"] == pytest.approx(400 / 11)
    assert st["opp empty slot share %"] == pytest.approx(100 / 11)
    assert st["opp error at pos_count 0 mean m"] == pytest.approx(1.0)
    assert st["opp error at pos_count 2 mean m"] == pytest.approx(3.0)


def test_full_game_statistics_look_like_real_games(full_game):
    data, gf = full_game
    assert gf.ok, gf.report.summary()
    st = summary(table_stats(gf.table, 9))
    # real: 4304..5135 rows, ~40 sequences; shares 31/32/16/19 %, errors 0.9 / 1.4 / 2.0 m
    assert 4000 <= st["rows per game (mean)"] <= 5500
    assert 20 <= st["PlayOn sequences per game"] <= 60
    assert 20 <= st["opp pos_count 0 share %"] <= 42
    assert 20 <= st["opp pos_count 1 share %"] <= 42
    assert 8 <= st["opp pos_count >= 3 share %"] <= 30
    assert st["opp empty slot share %"] < 8
    e0, e3, e5 = (st[f"opp error at pos_count {k} mean m"] for k in (0, 3, 5))
    assert 0.4 < e0 < e3 < e5 < 4.0
    assert 0.3 < st["ball error when seen mean m"] < 1.2
    assert st["self-localisation error mean m"] < 0.1
    # counts obey librcsc: players forgotten at 30, the observer's own slot at pos_count 0
    for o in schema.OPPONENTS:
        pc = gf.table.column(f"n_{o}_pos_count").to_numpy(zero_copy_only=False)
        assert np.nanmax(pc) < schema.FORGET_COUNT
    own = gf.table.column("n_tm9_pos_count").drop_null().to_numpy()
    assert len(own) > 0.95 * gf.table.num_rows and (own == 0).all()


def test_cli_writes_and_profiles(tmp_path, capsys):
    from cli.main import main

    out = tmp_path / "batch"
    assert main(["simulate", "--games", "2", "--out", str(out), "--seed", "1", "--cycles", "400", "--quiet"]) == 0
    files = sorted(out.glob("*.csv"))
    assert len(files) == 2
    md = tmp_path / "table.md"
    assert main(["simulate", "--profile", str(out), "--real", str(out), "--markdown", str(md)]) == 0
    text = md.read_text()
    assert "| opp pos_count 0 share % |" in text
    assert main(["inspect", str(files[0])]) == 0
    assert "layout      A" in capsys.readouterr().out
