"""A markdown report of one evaluation: the headline table, the breakdowns and the figures.

``write_report(result, folder)`` writes ``report.md`` and its PNG figures into ``folder``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from training import figures
from training.evaluate import DIST_LABELS, PC_LABELS, EvalResult, headline, noise_summary


def _f(v, digits=2):
    return "-" if v is None else f"{v:.{digits}f}"


def _pct(v):
    return "-" if v is None else f"{100 * v:.0f} %"


def write_report(result: EvalResult, folder: str | Path, *, title: str | None = None,
                 reference: str = "last_seen") -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    methods = list(result.errors)
    models = [m.name for m in result.methods if m.kind == "model"]
    figs = {"samples": figures.samples_per_pos_count(result, folder / "samples_per_pos_count.png"),
            "distance": figures.error_vs_distance(result, folder / "error_vs_distance.png"),
            "pos_count": figures.error_vs_pos_count(result, folder / "error_vs_pos_count.png")}
    heat = []
    # (a reference or the kinematic baseline left out, --no-baselines: no heatmap against it)
    pairs = [(m, reference) for m in models if reference in result.errors] + \
            [(m, "kinematic") for m in models[:1] if "kinematic" in result.errors]
    if len(models) >= 2:
        pairs.append((models[0], models[1]))
    for a, b in pairs:
        for scope in ("all", "opp5"):
            p = folder / (re.sub(r"[^A-Za-z0-9_.-]+", "_", f"heatmap_{a}_minus_{b}_{scope}").strip("_") + ".png")
            heat.append((a, b, scope, figures.heatmap_difference(result, a, b, p, scope=scope)))
    ref = result.metric(reference, "pos_count_ge3") if reference in result.errors else None
    L = [f"# {title or 'Evaluation ' + result.eval_id}", "",
         f"Source: {result.source_kind} `{result.source_id}` (snapshot `{result.snapshot_id}`), split `{result.split}`, "
         f"{len(result.windows)} windows of lookback {result.lookback}, {len(set(result.windows.game_id))} games.", "",
         "## Headline (metres)", "",
         "| method | mean pc>=3 | median | p90 | vs last-seen | known | forgotten (coverage) | opp5 pc>=3 | opp5 known |",
         "|---|---|---|---|---|---|---|---|---|"]
    for h in headline(result):
        gain = None if ref is None or h["mean_pc_ge3"] is None or h["method"] == reference else 1 - h["mean_pc_ge3"] / ref
        L.append(f"| {h['method']} | {_f(h['mean_pc_ge3'])} | {_f(h['median_pc_ge3'])} | {_f(h['p90_pc_ge3'])} | "
                 f"{_pct(gain)} | {_f(h['mean_known'])} | {_f(h['mean_unknown'])} ({_pct(h['coverage_unknown'])}) | "
                 f"{_f(h['opp5_mean_pc_ge3'])} | {_f(h['opp5_mean_known'])} |")
    L += noise_section(result, models, reference)
    for scope in ("all", "opp5"):
        L += _breakdown(result, methods, scope, "pos_count", "pos_count_bin", PC_LABELS,
                        f"## Mean error by pos_count ({scope}; n = samples)", "pos_count")
        L += _breakdown(result, methods, scope, "distance", "distance_bin", DIST_LABELS,
                        f"## Mean error by observer distance ({scope}, held opponents)", "distance (m)")
    L += ["", "## Figures", "", f"![samples per pos_count]({figs['samples'].name})", "",
          f"![error against distance]({figs['distance'].name})", "", f"![error against pos_count]({figs['pos_count'].name})", ""]
    for a, b, scope, p in heat:
        L += [f"Error difference {a} - {b} ({scope}; negative: {a} better):", "", f"![{a} - {b}]({p.name})", ""]
    L += ["Cells and bins with fewer than 100 samples are hidden in the heatmaps.", ""]
    out = folder / "report.md"
    out.write_text("\n".join(L))
    (folder / "metrics.json").write_text(json.dumps(result.metrics, default=str))
    return out


def noise_section(result: EvalResult, models: list[str], reference: str = "last_seen") -> list[str]:
    """Bootstrap intervals over test games (each model, the reference, the gains) and, per model,
    the pos_count bins where it is worse than ``reference`` (``training.evaluate.noise_summary``)."""
    n = noise_summary(result, models, reference)
    if n is None:
        return []
    L = ["", f"## Noise: {100 * n['confidence']:.0f} % intervals, paired bootstrap over {n['games']} games", "",
         "| method | mean pc>=3 | interval | gain over last-seen | interval |", "|---|---|---|---|---|"]
    for m, i in n["mean_pc_ge3"].items():
        g = n["gain_over_reference"].get(m)
        L.append(f"| {m} | {_f(i['value'], 3)} | [{_f(i['lo'], 3)}, {_f(i['hi'], 3)}] | "
                 + ("- | - |" if g is None else f"{100 * g['value']:.1f} % | [{100 * g['lo']:.1f}, {100 * g['hi']:.1f}] % |"))
    g = n["first_over_second"]
    if g is not None:
        L += ["", f"Gain of {models[0]} over {models[1]}: {100 * g['value']:.1f} % [{100 * g['lo']:.1f}, {100 * g['hi']:.1f}]."]
    for m, worse in n["worse_bins"].items():
        L += ["", f"{m} against {reference} per pos_count bin: " + (
            "not worse in any bin." if not worse else
            "worse in " + ", ".join(f"{r['pos_count_bin']} ({_f(r[m])} vs {_f(r[reference])} m)" for r in worse) + ".")]
    return L


def _breakdown(result, methods, scope: str, by: str, bin_key: str, labels, title: str, head: str) -> list[str]:
    """One markdown table: mean error per bin of ``by`` for every method, with the sample count."""
    out = ["", title, "", f"| {head} | n | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
    for lab in labels:
        n = result.metric(methods[0], by, scope=scope, stat="n", **{bin_key: lab})
        out.append(f"| {lab} | {n} | " + " | ".join(_f(result.metric(m, by, scope=scope, **{bin_key: lab}))
                                                 for m in methods) + " |")
    return out
