"""The figure an analysis declares: ``ss2d sql NAME --plot out.png`` draws it from the query's result.

A SQL file declares its figure in one comment line, e.g.
``-- plot: heatmap x=distance_m y=pos_count value=mean_error where=team:opponent min_samples=100``
(kinds: bar, line, heatmap; ``group`` splits lines, ``agg`` sum|mean folds the other columns,
``where`` keeps rows with column:value, ``min_samples`` hides heatmap cells with fewer samples,
``xmax`` caps a numeric x). ``parse_plot`` reads that line, ``plot_table`` draws a result table
with matplotlib (every row of it) into a PNG.

>>> parse_plot("-- plot: bar x=pos_count y=samples")
{'kind': 'bar', 'x': 'pos_count', 'y': 'samples'}
>>> parse_plot("select 1") is None
True
"""

from __future__ import annotations

PLOT_PREFIX = "-- plot:"


def parse_plot(text: str) -> dict | None:
    """The ``-- plot:`` line of a SQL text as a dict (``kind`` and its ``key=value`` words), or None."""
    for line in text.splitlines():
        if line.strip().startswith(PLOT_PREFIX):
            words = line.strip()[len(PLOT_PREFIX):].split()
            spec = {"kind": words[0]}
            for w in words[1:]:
                k, _, v = w.partition("=")
                spec[k] = v
            return spec
    return None


def as_number(v) -> float | None:
    """``v`` as a float, or None when it is not a number."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def plot_table(table, spec: dict, out: str, title: str) -> None:
    """Draw ``table`` (an Arrow table) as ``spec`` says into the PNG ``out``, titled ``title``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = table.to_pylist()
    if "where" in spec:
        k, _, v = spec["where"].partition(":")
        rows = [r for r in rows if str(r.get(k)) == v]
    x, kind = spec["x"], spec["kind"]
    xmax = as_number(spec.get("xmax"))
    if xmax is not None:
        rows = [r for r in rows if as_number(r[x]) is None or as_number(r[x]) <= xmax]

    def order(vals):
        vals = list(dict.fromkeys(vals))
        return sorted(vals, key=lambda v: (as_number(v) is None, as_number(v) if as_number(v) is not None else str(v)))

    fig, ax = plt.subplots(figsize=(9, 5))
    if kind == "heatmap":
        y, value = spec["y"], spec["value"]
        min_n = int(spec.get("min_samples", 0))
        xs, ys = order(r[x] for r in rows), order(r[y] for r in rows)
        grid = np.full((len(ys), len(xs)), np.nan)
        acc: dict = {}
        for r in rows:
            if "samples" in r and r["samples"] is not None and r["samples"] < min_n:
                continue
            if r[value] is not None:
                acc.setdefault((r[y], r[x]), []).append(float(r[value]))
        for (yy, xx), vs in acc.items():
            grid[ys.index(yy), xs.index(xx)] = float(np.mean(vs))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xs)), [str(v) for v in xs], rotation=90, fontsize=7)
        ax.set_yticks(range(len(ys)), [str(v) for v in ys], fontsize=7)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        fig.colorbar(im, ax=ax, label=value + (f" (cells with < {min_n} samples hidden)" if min_n else ""))
    else:
        yname, group, agg = spec["y"], spec.get("group"), spec.get("agg", "sum")
        groups = order(r[group] for r in rows) if group else [None]
        xs = order(r[x] for r in rows)
        for i, g in enumerate(groups):
            acc = {}
            for r in rows:
                if group and r[group] != g or r[yname] is None:
                    continue
                acc.setdefault(r[x], []).append(float(r[yname]))
            vals = [(np.mean(acc[v]) if agg == "mean" else np.sum(acc[v])) if v in acc else np.nan for v in xs]
            pos = np.arange(len(xs))
            if kind == "bar":
                w = 0.8 / len(groups)
                ax.bar(pos + i * w, vals, width=w, label=str(g) if group else None)
            else:
                ax.plot(pos, vals, marker="o", ms=3, label=str(g) if group else None)
        step = max(1, len(xs) // 40)
        ax.set_xticks(range(0, len(xs), step), [str(v) for v in xs][::step], rotation=90, fontsize=7)
        ax.set_xlabel(x)
        ax.set_ylabel(yname)
        if group:
            ax.legend(title=group, fontsize=8)
    ax.set_title(title + (f" ({spec['where'].replace(':', ' = ')})" if "where" in spec else ""))
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
