"""Issue 18: the shipped Foxglove layout named ``/scene/MODEL`` and ``/errors/MODEL`` (imported as
it was, its Plot and Raw Messages panels stayed empty), and ``/errors`` messages of a cycle with
no opponent at pos_count >= 3 had a null ``headline_mean_m``, the field the Plot drew (gaps).
Now the layouts written beside the predictions name the model's topics, and the plotted fields
have a value in every message, also in the cycles where the headline mean is null."""

from __future__ import annotations

import json

import numpy as np
from mcap.reader import make_reader

from pipeline import schema
from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.viewing import predictions as P
from pipeline.paths import Warehouse


def _predictions(wh: Warehouse, model: str, batch: str, game: str) -> None:
    import pyarrow.parquet as pq

    t = pq.read_table(wh.frames_file(batch, game))
    cycles = t.column("cycle").to_numpy()[::3]
    truth = np.stack([np.stack([t.column(f"a_{o}_{k}").to_numpy(zero_copy_only=False)[::3] for k in "xy"], -1)
                      for o in schema.OPPONENTS], 1).astype(float)
    estimate = truth + np.random.default_rng(len(model)).normal(0, 1, truth.shape)
    errors = np.hypot(*(estimate - truth).transpose(2, 0, 1))
    n = len(cycles)
    pos_count = np.where(np.arange(n)[:, None] % 2 == 0, 1.0, 4.0) * np.ones((1, schema.N_PLAYERS))
    head = pos_count >= 3
    mean = np.where(head.any(1), np.where(head, errors, 0).sum(1) / np.maximum(head.sum(1), 1), np.nan)
    preds = P.GamePredictions(model=model, game_id=game, batch_id=batch, cycles=cycles, estimate=estimate,
                              truth=truth, noisy=truth.copy(), errors=errors, pos_count=pos_count,
                              headline_mean=mean, headline_n=head.sum(1), headline_pos_count=3)
    P.write_predictions(preds, wh.predictions_file(model, batch, game), time_base_ns=P.game_time_base(wh, batch, game))


def test_written_layouts_name_the_files_topics_and_plot_no_nulls(tmp_path, golden_path):
    from pipeline.ingest.worker import ingest_file
    from training.game_predictions import write_layouts

    wh = Warehouse(tmp_path)
    row = ingest_file(str(golden_path), "b1", Warehouse(tmp_path))
    con = db.connect(wh)
    try:
        manifest.upsert(con, [row])
    finally:
        con.close()
    game = row["game_id"]
    for m in ("ma", "mb"):
        _predictions(wh, m, "b1", game)
    layouts = write_layouts(wh, ["ma", "mb"])
    assert [x["kind"] for x in layouts] == ["model", "model", "comparison"]
    for x in layouts:
        text = open(x["path"]).read()
        assert "/MODEL" not in text
        lay = json.loads(text)
        have = set()
        for path in [wh.archive_file("b1", game)] + [wh.predictions_file(m, "b1", game) for m in x["models"]]:
            with open(path, "rb") as f:
                have |= {c.topic for c in make_reader(f).get_summary().channels.values()}
        plot = lay["configById"]["Plot!errors"]
        named = set(lay["configById"]["3D!pitch"]["topics"]) | {p["value"].split(".")[0] for p in plot["paths"]}
        named.add(lay["configById"]["RawMessages!errors"]["topicPath"])
        assert named <= have
        for p in plot["paths"]:
            topic, field = p["value"].split(".", 1)
            with open(wh.predictions_file(topic.split("/")[-1], "b1", game), "rb") as f:
                msgs = [json.loads(m.data) for _s, _c, m in make_reader(f).iter_messages(topics=[topic])]
            assert any(m["headline_mean_m"] is None for m in msgs)  # the cycles that used to leave gaps
            for m in msgs:
                v = (next(o["error_m"] for o in m["opponents"] if o["unum"] == lay["globalVariables"]["opponent"])
                     if field.startswith("opponents") else m[field])
                assert isinstance(v, float), (p["value"], m["cycle"])
