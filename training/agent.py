"""The agent side of an exported model: one raw world-model row in, the 11 opponents out.

An agent calls the exported ONNX model (``ss2d models export``; its graph holds the network, the
target decoding and the served blend) once per PlayOn cycle on the window of its last L rows.
Rebuilding that window from L raw rows every cycle costs L times the feature scaling (~400 us at
lookback 10, more than the session run itself); ``WindowBuffer`` scales only the new row, with
``pipeline.snapshot.features.make_features_matrix`` itself (the trainer's features, never a copy of its
rules), into a doubled ring buffer whose window is a contiguous view: no row is copied again.

A window starts at each PlayOn sequence start, as the training windows do
(``pipeline.schema.sequence_ids``: a new sequence wherever the cycle is not the previous one + 1),
and the first L - 1 rows of a sequence give no window (training has none there).

>>> import numpy as np
>>> from pipeline import schema
>>> buf = WindowBuffer(3)
>>> row = np.full(len(schema.FEATURE_COLUMNS), np.nan)
>>> [buf.push(row, cycle=c) is None for c in (1, 2, 3, 4, 10, 11, 12)]
[True, True, False, False, True, True, False]
>>> buf.push(row, cycle=13).shape
(1, 3, 184)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import schema
from pipeline.snapshot.features import make_features_matrix

N_FEATURES = len(schema.FEATURE_COLUMNS)


class WindowBuffer:
    """The last ``lookback`` scaled feature rows of the current PlayOn sequence.

    Each row is stored twice, at ``k % L`` and ``k % L + L``, so the window oldest-first is always
    the contiguous slice ``[k % L + 1, k % L + 1 + L)``. ``push`` returns that slice as a
    (1, L, 184) float32 view (valid until the next ``push``), or None while the sequence holds
    fewer than L rows. Not thread-safe: one buffer per agent thread.
    """

    def __init__(self, lookback: int, *, unknown: str = "paper"):
        """``unknown``: the unknown-position variant the run's snapshot was built with
        (``ss2d build-training --unknown``)."""
        if int(lookback) < 1:
            raise ValueError(f"lookback must be >= 1, got {lookback}")
        self.lookback = int(lookback)
        self.unknown = unknown
        self._rows = np.zeros((2 * self.lookback, N_FEATURES), np.float32)
        self._n = 0  # rows pushed since the sequence started
        self._cycle: int | None = None

    def reset(self) -> None:
        """Start a new PlayOn sequence: the next L - 1 pushes give no window."""
        self._n = 0
        self._cycle = None

    def __len__(self) -> int:
        """Rows of the current sequence held (at most L)."""
        return min(self._n, self.lookback)

    def push(self, row: np.ndarray, cycle: int | None = None) -> np.ndarray | None:
        """Append one raw row (the 184 values of ``pipeline.schema.FEATURE_COLUMNS`` in raw units,
        NaN where the world model holds nothing). With ``cycle``, a cycle that is not the
        previous one + 1 starts a new sequence first (call ``reset`` yourself without it).
        Returns the (1, L, 184) window ending at this row, or None for a sequence's first L - 1 rows."""
        if cycle is not None:
            cycle = int(cycle)
            if self._cycle is None or cycle != self._cycle + 1:
                self._n = 0
            self._cycle = cycle
        row = np.asarray(row, dtype=np.float64)
        if row.size != N_FEATURES:
            raise ValueError(f"a row holds the {N_FEATURES} values of pipeline.schema.FEATURE_COLUMNS, got {row.size}")
        f = make_features_matrix(row.reshape(1, N_FEATURES), unknown=self.unknown)[0]
        L = self.lookback
        i = self._n % L
        self._rows[i] = f
        self._rows[i + L] = f
        self._n += 1
        if self._n < L:
            return None
        return self._rows[None, i + 1:i + 1 + L]


def agent_session(path: str | Path):
    """An onnxruntime session as an agent would hold it: one thread, sequential."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


class OnnxAgent:
    """An exported model (``model.onnx``, served blend in the graph) fed one raw row a cycle.

    >>> agent = OnnxAgent("model.onnx", lookback=10)        # doctest: +SKIP
    >>> xy = agent.step(world_row, cycle=wm_cycle)           # doctest: +SKIP
    >>> # xy: (11, 2) metres of opponents 1..11, or None for a sequence's first L - 1 cycles
    """

    def __init__(self, path: str | Path, lookback: int, *, session=None, unknown: str = "paper"):
        self.session = session if session is not None else agent_session(path)
        self.buffer = WindowBuffer(lookback, unknown=unknown)

    def reset(self) -> None:
        self.buffer.reset()

    def step(self, row: np.ndarray, cycle: int | None = None) -> np.ndarray | None:
        """One cycle's whole work: append the row, run the model on the window (the graph decodes
        and blends). Returns (11, 2) x, y in metres of opponents 1..11, or None (no window yet)."""
        window = self.buffer.push(row, cycle)
        if window is None:
            return None
        return self.session.run(None, {"window": window})[0].reshape(11, 2)
