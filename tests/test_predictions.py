"""A model's predictions as MCAP topics (issue 12): per scored cycle one ``/denoised/<model>``
message holding what ``ss2d evaluate`` scored, at the archive's log time of that cycle, a scene
that Foxglove's own message classes parse, and an error per cycle for the Plot panel."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from mcap.reader import make_reader

from pipeline import archive, schema
from pipeline.warehouse import db
from pipeline.viewing import predictions as P
from pipeline.paths import Warehouse

torch.set_num_threads(1)

BATCH = "golden"
OPP = [schema.OBJECTS.index(f"opp{u}") for u in range(1, schema.N_PLAYERS + 1)]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A warehouse with the golden file cut into 4 games (archives written), a snapshot of them,
    a one-epoch model trained on it and its evaluation with ``--archive``."""
    from cli.main import main
    from pipeline.ingest import manifest
    from pipeline.ingest.worker import ingest_file
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.splits import SplitSpec
    from tests.helpers_snapshot import golden_pieces
    from training.train import TrainConfig, train

    tmp = tmp_path_factory.mktemp("pred")
    wh = Warehouse.at(tmp / "wh")
    rows = [ingest_file(str(f), BATCH, wh, mcap=True) for f in golden_pieces(tmp / "csv", 4)]
    con = db.connect(wh)
    try:
        manifest.upsert(con, rows)
    finally:
        con.close()
    ids = [r["game_id"] for r in rows]
    snap = build_snapshot(wh, split=SplitSpec(method="games", validation_games=(ids[2],), test_games=(ids[3],)),
                          lookbacks=(1, 5, 10), workers=1, overlap=False).path
    run = train(TrainConfig(snapshot=str(snap), model="dnn1", lookback=5, epochs=1, eval_batches=2,
                            warehouse=str(wh.root), progress=False, num_threads=1))
    # a second model, so that the evaluation writes the two-model comparison layout too
    other = train(TrainConfig(snapshot=str(snap), model="dnn1", lookback=5, epochs=1, eval_batches=2, seed=1,
                              warehouse=str(wh.root), progress=False, num_threads=1))
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["evaluate", "--batch", BATCH, "--model", run.run_id, "--model", other.run_id,
                     "--warehouse", str(wh.root), "--archive", "--json"]) == 0
    return {"wh": wh, "run_id": run.run_id, "other": other.run_id, "games": ids, "out": json.loads(buf.getvalue())}


def read(path, topic):
    """(log times, decoded messages, schema, channel) of one topic, read with the ``mcap`` library."""
    times, msgs, sch, chan = [], [], None, None
    with open(path, "rb") as f:
        for s, c, m in make_reader(f).iter_messages(topics=[topic]):
            times.append(m.log_time)
            msgs.append(m.data)
            sch, chan = s, c
    return np.array(times, dtype=np.int64), msgs, sch, chan


def evaluation(wh, run_id):
    """The evaluation ``ss2d evaluate --batch`` runs, repeated in-process for its arrays."""
    from cli.commands.evaluate import model_methods
    from pipeline.snapshot import open_snapshot
    from training.evaluate import Method, batch_snapshot, evaluate_snapshot
    from training.registry import Registry

    methods = [Method("last_seen", "baseline"), Method("kinematic", "baseline")] + model_methods(Registry(wh), [run_id])
    snap = open_snapshot(batch_snapshot(wh, BATCH))
    return evaluate_snapshot(snap, methods, split="test", source_kind="batch", source_id=BATCH), methods[-1]


def test_denoised_positions_equal_what_evaluate_scored(trained):
    wh, run_id = trained["wh"], trained["run_id"]
    res, model = evaluation(wh, run_id)
    files = trained["out"]["predictions"]
    assert sorted(files) == sorted(str(wh.predictions_file(m, BATCH, g)) for g in trained["games"]
                                   for m in (run_id, trained["other"]))
    t = P.topics(run_id)
    for game in trained["games"]:
        idx = np.flatnonzero(res.windows.game_id == game)
        idx = idx[np.argsort(res.windows.end_cycle[idx])]
        assert len(idx) > 0
        times, datas, sch, chan = read(wh.predictions_file(run_id, BATCH, game), t["denoised"])
        assert (sch.name, sch.encoding, chan.message_encoding) == (archive.WORLD_SCHEMA_NAME, "protobuf", "protobuf")
        assert sch.data == archive.world_descriptor()
        cls = archive.message_class(archive.WORLD_SCHEMA_NAME)
        msgs = [cls.FromString(d) for d in datas]
        # one message per scored cycle, in cycle order
        assert [m.cycle for m in msgs] == res.windows.end_cycle[idx].tolist()
        est = np.array([[[m.x[i], m.y[i]] for i in OPP] for m in msgs], dtype=np.float64)
        scored = res.predictions[model.name][idx].reshape(len(idx), -1, 2)
        assert np.array_equal(est, scored.astype(np.float32).astype(np.float64))
        # the model's estimates only: teammates, ball and every other field unknown
        assert all(np.isnan(m.x[0]) and np.isnan(m.x[1]) and np.all(np.isnan(m.pos_count)) for m in msgs)
        # at the archive's log time of the same cycle
        a_cycles, a_times, _cube = archive.read_world(wh.archive_file(BATCH, game), "n")
        at = dict(zip(a_cycles.tolist(), a_times.tolist()))
        assert times.tolist() == [at[m.cycle] for m in msgs]


def test_errors_topic_holds_the_evaluations_errors_and_the_headline_mean(trained):
    from training.evaluate import HEADLINE_POS_COUNT

    wh, run_id = trained["wh"], trained["run_id"]
    res, model = evaluation(wh, run_id)
    game = trained["games"][0]
    idx = np.flatnonzero(res.windows.game_id == game)
    idx = idx[np.argsort(res.windows.end_cycle[idx])]
    times, datas, sch, chan = read(wh.predictions_file(run_id, BATCH, game), P.topics(run_id)["errors"])
    assert (sch.encoding, chan.message_encoding) == ("jsonschema", "json")
    assert json.loads(sch.data) == P.ERRORS_SCHEMA
    msgs = [json.loads(d) for d in datas]
    assert len(msgs) == len(idx) and set(msgs[0]) == set(P.ERRORS_SCHEMA["properties"])
    err = np.array([[o["error_m"] for o in m["opponents"]] for m in msgs], dtype=np.float64)
    assert np.allclose(err, res.errors[model.name][idx], rtol=0, atol=1e-9)
    pc = res.windows.pos_count[idx]
    got_pc = np.array([[np.nan if o["pos_count"] is None else o["pos_count"] for o in m["opponents"]] for m in msgs])
    assert np.array_equal(np.isnan(got_pc), np.isnan(pc)) and np.array_equal(got_pc[~np.isnan(pc)], pc[~np.isnan(pc)])
    held = ~np.isnan(pc) & (np.nan_to_num(pc, nan=-1) >= HEADLINE_POS_COUNT)
    assert held.any() and (~held).any()
    for i in range(len(msgs)):
        want = res.errors[model.name][idx[i]][held[i]]
        got = msgs[i]["headline_mean_m"]
        assert (got is None) if len(want) == 0 else got == pytest.approx(want.mean(), abs=1e-9)
        assert msgs[i]["headline_n"] == len(want) and msgs[i]["headline_pos_count"] == HEADLINE_POS_COUNT
    # the mean over the game's headline slots equals the evaluation's per-slot errors there
    assert np.nansum([m["headline_mean_m"] * m["headline_n"] for m in msgs if m["headline_n"]]) == pytest.approx(
        res.errors[model.name][idx][held].sum())


def test_scene_reads_back_with_foxglove_schemas(trained):
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    wh, run_id = trained["wh"], trained["run_id"]
    forgotten = lines = 0
    for game in trained["games"]:
        path = wh.predictions_file(run_id, BATCH, game)
        f, n = check_scene(path, P.topics(run_id), SceneUpdate)
        forgotten, lines = forgotten + f, lines + n
    assert forgotten > 0 and lines > 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}[P.PROVENANCE_RECORD]
        counts = reader.get_summary().statistics.channel_message_counts
    assert meta["model_id"] == run_id and meta["game_id"] == game and meta["batch_id"] == BATCH
    assert meta["eval_id"] and meta["snapshot_id"]
    assert len(set(counts.values())) == 1 and len(counts) == 3


def check_scene(path, t, SceneUpdate):
    """Check every ``/scene/<model>`` message of a file; returns (forgotten opponents, lines)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    times, datas, sch, chan = read(path, t["scene"])
    _t, errs, _s, _c = read(path, t["errors"])
    # the schema record builds the same message type Foxglove's package declares
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(sch.data).file:
        pool.Add(fd)
    from_record = message_factory.GetMessageClass(pool.FindMessageTypeByName(sch.name))
    assert sch.name == "foxglove.SceneUpdate" and len(datas) == len(errs) > 0
    forgotten = lines = 0
    for t, d, e in zip(times, datas, errs):
        m = SceneUpdate.FromString(d)
        assert from_record.FromString(d).SerializeToString() == m.SerializeToString()
        assert [x.id for x in m.entities] == [f"opp{u}" for u in range(1, 12)]
        opps = json.loads(e)["opponents"]
        for ent, o in zip(m.entities, opps):
            assert ent.frame_id == archive.FRAME_ID
            assert ent.timestamp.seconds * 1_000_000_000 + ent.timestamp.nanos == t
            assert ent.lifetime.ToNanoseconds() == P.SCENE_LIFETIME_NS
            if o["pos_count"] is None:  # forgotten: the estimate only
                forgotten += 1
                assert len(ent.spheres) == 1 and not ent.cubes and not ent.lines
            else:
                assert len(ent.cubes) == 1 and len(ent.spheres) == 2 and len(ent.lines) == 1
                line = ent.lines[0]
                (ax, ay), (bx, by) = [(p.x, p.y) for p in line.points]
                assert (ax, ay) == (ent.spheres[0].pose.position.x, ent.spheres[0].pose.position.y)
                assert (bx, by) == (ent.cubes[0].pose.position.x, ent.cubes[0].pose.position.y)
                assert np.hypot(ax - bx, ay - by) == pytest.approx(o["error_m"], abs=1e-6)
                c = line.color
                assert (c.r, c.g, c.b, c.a) == pytest.approx(P.error_color(o["error_m"]))
                lines += 1
    return forgotten, lines


def test_error_colour_goes_from_green_to_red():
    assert P.error_color(0.0) == (0.0, 1.0, 0.0, 1.0)
    assert P.error_color(P.ERROR_SCALE_M / 2) == (1.0, 1.0, 0.0, 1.0)
    assert P.error_color(3 * P.ERROR_SCALE_M) == (1.0, 0.0, 0.0, 1.0)


def test_predict_one_game_writes_what_evaluate_wrote_and_a_layout(trained, tmp_path, capsys):
    from cli.main import main

    wh, run_id = trained["wh"], trained["run_id"]
    game = trained["games"][1]
    path = wh.predictions_file(run_id, BATCH, game)
    t = P.topics(run_id)
    before = {k: read(path, v)[:2] for k, v in t.items()}
    path.unlink()
    layout = tmp_path / "layout.json"
    assert main(["predict", "--model", run_id, "--game", game, "--warehouse", str(wh.root), "--layout", str(layout),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [f["path"] for f in out["files"]] == [str(path)]
    for k, v in t.items():
        times, datas = read(path, v)[:2]
        assert np.array_equal(times, before[k][0])
        if k != "errors":  # the same bytes; the errors message too, as JSON values
            assert datas == before[k][1]
        else:
            assert [json.loads(d) for d in datas] == [json.loads(d) for d in before[k][1]]
    # the layout names this model's topics, and every topic it names is in the archive or the predictions
    lay = json.loads(layout.read_text())
    text = json.dumps(lay)
    assert f"/{P.MODEL_PLACEHOLDER}" not in text and t["errors"] in text
    panel3d = next(v for k, v in lay["configById"].items() if k.startswith("3D!"))
    with open(path, "rb") as f:
        have = {c.topic for c in make_reader(f).get_summary().channels.values()}
    with open(wh.archive_file(BATCH, game), "rb") as f:
        have |= {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert set(panel3d["topics"]) <= have and t["scene"] in panel3d["topics"]
    plot = next(v for k, v in lay["configById"].items() if k.startswith("Plot!"))
    assert all(p["value"].split(".")[0] in have for p in plot["paths"])
    raw = next(v for k, v in lay["configById"].items() if k.startswith("RawMessages!"))
    assert raw["topicPath"] in have


def test_usage_errors_are_one_line_and_exit_2(trained, capsys):
    from cli.main import main

    wh = str(trained["wh"].root)
    assert main(["predict", "--model", trained["run_id"], "--game", "nosuchgame", "--warehouse", wh]) == 2
    err = capsys.readouterr().err
    assert "nosuchgame" in err and "not in the warehouse" in err and len(err.strip().splitlines()) == 1
    assert main(["predict", "--model", "nosuchmodel", "--game", trained["games"][0], "--warehouse", wh]) == 2
    assert "nosuchmodel" in capsys.readouterr().err
    assert main(["evaluate", "--batch", BATCH, "--archive", "--warehouse", str(trained["wh"].root / "empty")]) == 2
    err = capsys.readouterr().err
    assert "--archive" in err and "no model" in err and len(err.strip().splitlines()) == 1


# ----------------------------------------------------------------------------------------
# the layouts ss2d writes (issue 18): filled in, each topic they name in the files they go with,
# and no gap in what the Plot panel draws


def named_topics(layout: dict) -> set[str]:
    """The topics a layout names, read as ``tools/foxglove-check/check.mjs`` reads them (3D
    panel topics, the topic of each Plot path and of the Raw Messages topic and diff paths);
    written apart from ``pipeline.viewing.predictions.layout_topics`` so that one does not check itself."""
    out = set()
    for pid, cfg in layout["configById"].items():
        kind = pid.split("!")[0]
        if kind == "3D":
            out |= set(cfg["topics"])
        elif kind == "Plot":
            out |= {p["value"].split(".")[0] for p in cfg["paths"]}
        elif kind == "RawMessages":
            out |= {cfg[k].split(".")[0] for k in ("topicPath", "diffTopicPath") if cfg.get(k)}
    return out


def file_topics(*paths) -> set[str]:
    """The topics with at least one message in the files, from each file's summary (mcap reader)."""
    have = set()
    for path in paths:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        counts = summary.statistics.channel_message_counts
        have |= {c.topic for cid, c in summary.channels.items() if counts.get(cid, 0) > 0}
    return have


def plotted_values(msg: dict, path_after_topic: str, variables: dict) -> list:
    """The values a Plot path picks from one JSON message: ``a.b``, ``a[:]{k==v}.b`` (``$var``
    from the layout's global variables)."""
    import re

    values = [msg]
    for part in path_after_topic.split("."):
        m = re.fullmatch(r"(\w+)(\[:\])?(?:\{(\w+)==(\$?\w+)\})?", part)
        assert m, f"plot path part {part!r} not understood"
        name, each, key, want = m.groups()
        nxt = []
        for v in values:
            v = v[name]
            items = v if each else [v]
            if key:
                want_v = variables[want[1:]] if want.startswith("$") else int(want)
                items = [x for x in items if x[key] == want_v]
            nxt += items
        values = nxt
    return values


def test_evaluate_archive_writes_a_filled_in_layout_per_model_and_a_comparison(trained):
    wh, models = trained["wh"], [trained["run_id"], trained["other"]]
    layouts = trained["out"]["layouts"]
    assert [(x["kind"], x["models"]) for x in layouts] == [("model", [models[0]]), ("model", [models[1]]),
                                                           ("comparison", models)]
    assert [x["path"] for x in layouts] == [str(wh.predictions_layout(models[0])), str(wh.predictions_layout(models[1])),
                                            str(wh.comparison_layout(*models))]
    for x in layouts:
        lay = json.loads(open(x["path"]).read())
        assert f"/{P.MODEL_PLACEHOLDER}" not in json.dumps(lay)
        named = named_topics(lay)
        # every model's three panels are there: its scene in 3D, its errors in Plot and Raw Messages
        for m in x["models"]:
            assert {P.topics(m)["scene"], P.topics(m)["errors"]} <= named
        for game in trained["games"]:
            have = file_topics(wh.archive_file(BATCH, game), *(wh.predictions_file(m, BATCH, game) for m in x["models"]))
            assert named <= have, f"{x['path']}: {sorted(named - have)} in none of the files of {game}"
    # the comparison draws each model's lines apart (labelled) and diffs the second's errors
    comp = json.loads(open(layouts[2]["path"]).read())
    plot = next(v for k, v in comp["configById"].items() if k.startswith("Plot!"))
    labels = [p["label"] for p in plot["paths"]]
    assert len(labels) == len(set(labels)) == 2 * len(json.loads(P.LAYOUT_TEMPLATE.read_text())["configById"]
                                                      ["Plot!errors"]["paths"])
    raw = next(v for k, v in comp["configById"].items() if k.startswith("RawMessages!"))
    assert (raw["topicPath"], raw["diffTopicPath"]) == (P.topics(models[0])["errors"], P.topics(models[1])["errors"])
    # the command line prints where they are
    from cli.commands.evaluate import format_headline

    text = format_headline(trained["out"])
    assert all(x["path"] in text for x in layouts)


def test_no_errors_message_has_a_null_in_a_plotted_field(trained):
    wh = trained["wh"]
    headline_gaps = 0
    for x in trained["out"]["layouts"]:
        lay = json.loads(open(x["path"]).read())
        plots = [v for k, v in lay["configById"].items() if k.startswith("Plot!")]
        assert plots
        for game in trained["games"]:
            msgs = {}
            for m in x["models"]:
                topic = P.topics(m)["errors"]
                msgs[topic] = [json.loads(d) for d in read(wh.predictions_file(m, BATCH, game), topic)[1]]
            for plot in plots:
                for p in plot["paths"]:
                    topic, rest = p["value"].split(".", 1)
                    for opponent in range(1, schema.N_PLAYERS + 1):  # whichever opponent the variable names
                        for msg in msgs[topic]:
                            vals = plotted_values(msg, rest, {**lay["globalVariables"], "opponent": opponent})
                            assert len(vals) == 1 and isinstance(vals[0], float), (x["path"], p["value"], msg["cycle"])
            headline_gaps += sum(msg["headline_mean_m"] is None for ms in msgs.values() for msg in ms)
    # the headline mean does have gaps (cycles with no opponent at pos_count >= 3): it is not plotted
    assert headline_gaps > 0


def test_mean_is_over_every_scored_opponent(trained):
    wh, run_id = trained["wh"], trained["run_id"]
    res, model = evaluation(wh, run_id)
    game = trained["games"][0]
    idx = np.flatnonzero(res.windows.game_id == game)
    idx = idx[np.argsort(res.windows.end_cycle[idx])]
    msgs = [json.loads(d) for d in read(wh.predictions_file(run_id, BATCH, game), P.topics(run_id)["errors"])[1]]
    err = res.errors[model.name][idx]
    assert [m["n_scored"] for m in msgs] == np.count_nonzero(~np.isnan(err), axis=1).tolist()
    assert np.allclose([m["mean_m"] for m in msgs], np.nanmean(err, axis=1), rtol=0, atol=1e-9)


def test_the_repository_layout_is_a_template_and_nothing_names_the_old_file():
    import subprocess

    from pipeline.paths import REPO_ROOT

    assert P.LAYOUT_TEMPLATE.name.endswith(".template.json")
    assert f"/{P.MODEL_PLACEHOLDER}" in P.LAYOUT_TEMPLATE.read_text()
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO_ROOT, capture_output=True, text=True, check=True).stdout.split()
    old = "ss2d-layout" + ".json"
    assert not [f for f in tracked if (REPO_ROOT / f).is_file() and old in (REPO_ROOT / f).read_text(errors="replace")]
