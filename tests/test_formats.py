"""Readers and writers of layouts A, B and C: column mapping, sniffing, round trips."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline import schema
from pipeline.formats import LAYOUTS, from_columns, sniff, to_matrix
from pipeline.formats.layout_c import CARRIED
from pipeline.ingest.gamefile import read_game_bytes


def test_schema_shape():
    assert len(schema.FRAME_COLUMNS) == 1 + 2 * 23 * 8
    assert len(schema.FEATURE_COLUMNS) == 184 and len(schema.TARGET_COLUMNS) == 22
    assert len(set(schema.FRAME_COLUMNS)) == len(schema.FRAME_COLUMNS)
    assert schema.FRAME_SCHEMA.field("n_opp11_body_count").type == pa.int16()
    assert schema.FRAME_SCHEMA.field("a_ball_x").type == pa.float32()
    assert len(CARRIED) == 275


def test_golden_columns_map_to_file_fields(golden_bytes):
    """Independent check of the column map: tokens of the file vs canonical columns."""
    t = read_game_bytes(golden_bytes, "golden.csv").table
    lines = golden_bytes.decode().splitlines()
    for i in (0, 123, 399):
        tok = lines[i].split(",")
        assert len(tok) == 371 and tok[-1] == ""
        assert t.column("cycle")[i].as_py() == int(tok[0]) == int(tok[185])
        for k, obj in enumerate(schema.OBJECTS):
            for f_i, f in enumerate(schema.FIELDS):
                for w, base in (("n", 1), ("a", 186)):
                    raw = tok[base + 8 * k + f_i]
                    got = t.column(f"{w}_{obj}_{f}")[i].as_py()
                    if raw == "nan":
                        assert got is None
                    else:
                        assert got == pytest.approx(float(raw), rel=1e-6, abs=1e-30)


@pytest.mark.parametrize("layout", ["A", "B", "C"])
def test_golden_roundtrip_each_layout(golden_bytes, layout):
    t = read_game_bytes(golden_bytes, "golden.csv").table
    out = LAYOUTS[layout].write(t)
    gf = read_game_bytes(out, f"rewritten_{layout}.csv")
    assert gf.layout == layout and gf.ok, gf.report.summary()
    assert gf.table.equals(LAYOUTS[layout].normalize(t))


def test_layout_a_writer_matches_extractor_bytes(golden_bytes):
    """Except float32 subnormals (|v| < 1.2e-38), rewriting the real file gives its bytes back."""
    t = read_game_bytes(golden_bytes, "golden.csv").table
    ours = LAYOUTS["A"].write(t).decode().splitlines()
    theirs = golden_bytes.decode().splitlines()
    assert len(ours) == len(theirs)
    diff = total = 0
    for a, b in zip(ours, theirs):
        for x, y in zip(a.split(","), b.split(",")):
            total += 1
            if x != y:
                diff += 1
                assert abs(float(y)) < 1.2e-38 and abs(float(x) - float(y)) < 1e-43
    assert diff < 0.01 * total


def test_layout_c_header_and_code_sentinel(golden_bytes):
    t = read_game_bytes(golden_bytes, "golden.csv").table
    out = LAYOUTS["C"].write(t, header=True, unknown="code")
    assert out.startswith(b"cycle,n_ball_x,")
    assert b"-105,-105," in out
    gf = read_game_bytes(out, "with_header.csv")
    assert gf.layout == "C" and gf.ok, gf.report.summary()
    assert gf.table.equals(LAYOUTS["C"].normalize(t))


def test_sniff():
    assert sniff("1," * 370 + "").name == "A"
    assert sniff(",".join(["2.500000000000000000e+01"] * 369)).name == "B"
    assert sniff(",".join(["1"] * 275)).name == "C"
    assert sniff(",".join(["1"] * 100)) is None
    assert sniff("\ufeff" + "1," * 370).name == "A"


# ----------------------------------------------------------------------------------------
# property tests: random canonical frames, NULLs included


def _six_digits(a: np.ndarray) -> np.ndarray:
    return np.array([float(f"{v:.6g}") for v in a.ravel()]).reshape(a.shape)


def random_frames(seed: int, n: int, p_missing: float, p_unknown_vel: float) -> pa.Table:
    rng = np.random.default_rng(seed)
    cols: dict[str, np.ndarray] = {"cycle": np.cumsum(rng.integers(1, 4, n)).astype(float)}
    for w in schema.WORLDS:
        for o in schema.OBJECTS:
            present = np.ones(n, bool) if w == "a" else rng.random(n) >= p_missing
            d = {}
            for f in ("x", "y", "vx", "vy", "body"):
                dom = schema.DOMAINS[f]
                v = rng.uniform(dom.lo, dom.hi, n) * (10.0 ** -rng.integers(0, 8, n))
                d[f] = _six_digits(v)
            for f in schema.COUNT_FIELDS:
                dom = schema.count_domain(w, o, f)
                d[f] = rng.integers(dom.lo, dom.hi + 1, n).astype(float)
            if w == "n":
                unknown_vel = rng.random(n) < p_unknown_vel
                d["vel_count"][unknown_vel] = schema.NEVER_KNOWN
                d["vx"][unknown_vel] = 0.0
                d["vy"][unknown_vel] = 0.0
            if o == "ball":  # the ball has no body: Layout A's placeholder zeros
                d["body"][:] = 0.0
                d["body_count"][:] = 0.0
            for f, v in d.items():
                cols[f"{w}_{o}_{f}"] = np.where(present, v, np.nan)
    return from_columns(cols, n)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), p_missing=st.sampled_from([0.0, 0.1, 0.5, 1.0]),
       p_unknown_vel=st.sampled_from([0.0, 0.3]), layout=st.sampled_from(["A", "B", "C"]))
def test_roundtrip_property(seed, n, p_missing, p_unknown_vel, layout):
    t = random_frames(seed, n, p_missing, p_unknown_vel)
    out = LAYOUTS[layout].write(t)
    gf = read_game_bytes(out, f"prop_{layout}.csv")
    assert gf.layout == layout
    assert gf.ok, gf.report.summary()
    expected = LAYOUTS[layout].normalize(t)
    assert gf.table.equals(expected)
    if layout == "A":  # layout A carries everything
        assert gf.table.equals(t)


def test_normalize_b_drops_only_what_b_cannot_carry():
    t = random_frames(7, 50, 0.2, 0.3)
    nb = LAYOUTS["B"].normalize(t)
    m, mb = to_matrix(t), to_matrix(nb)
    assert np.array_equal(np.isnan(m[:, 185:]), np.isnan(mb[:, 185:]))  # accurate block untouched
    j = schema.FRAME_COLUMNS.index("n_opp3_vel_count")
    unknown = m[:, j] > schema.UNKNOWN_COUNT
    assert np.isnan(mb[unknown, j]).all() and np.array_equal(mb[~unknown, j], m[~unknown, j], equal_nan=True)
