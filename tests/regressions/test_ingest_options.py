"""Issue 11, part 5: the ingest options were threaded through six signatures, each restating the
defaults, and checked in one of them; a deployment run with ``scene_every=0`` could start a Dask
cluster and then fail every file. Now they are one frozen ``IngestOptions``, checked when made:
the flow makes it before any task runs, the worker takes it whole."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from pipeline.errors import UsageError
from pipeline.ingest.ingest_options import DEFAULTS, IngestOptions
from pipeline.paths import Warehouse
from tests.test_ingest_batches import GOLDEN, good_name


def test_a_flow_run_with_scene_every_0_fails_at_once_in_one_line(prefect_harness, tmp_path):
    """The real flow under Prefect (as a deployment runs it, parameters by name): one
    ``UsageError`` line, raised before the first task, so no cluster starts and nothing is
    written."""
    from prefect import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    from flows.ingest import ingest

    batch, root = tmp_path / "b1", tmp_path / "wh"
    batch.mkdir()
    (batch / good_name(1)).write_bytes(GOLDEN.read_bytes())
    state = ingest(batch_dir=str(batch), warehouse_root=str(root), scene_every=0, return_state=True)
    assert state.is_failed()
    with pytest.raises(UsageError) as e:
        state.result()
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and "scene_every" in msg and "from 1 to" in msg, msg
    assert not root.exists()  # plan_batch, the first task, creates the database: it never ran

    async def task_runs():
        async with get_client() as client:
            return await client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[state.state_details.flow_run_id])))

    import asyncio

    assert asyncio.run(task_runs()) == []


def test_the_flow_parameters_are_the_options_with_their_defaults():
    """Users keep the flow's parameter names and defaults (``--param scene_every=1``); both come
    from ``IngestOptions``, so the two cannot drift apart."""
    from flows.ingest import ingest

    params = inspect.signature(ingest.fn).parameters
    assert list(params)[:3] == ["batch_dir", "batch_id", "warehouse_root"]
    assert set(params) - {"batch_dir", "batch_id", "warehouse_root"} == set(IngestOptions.names())
    for f in dataclasses.fields(IngestOptions):
        assert params[f.name].default == getattr(DEFAULTS, f.name), f.name


@pytest.mark.parametrize("kw, words", [
    ({"scene_every": 0}, "scene_every (--scene-every) must be an integer from 1"),
    ({"scene_every": 2.5}, "scene_every (--scene-every) must be an integer"),
    ({"workers": 0}, "workers (--workers) must be an integer from 1"),
    ({"max_file_bytes": 0}, "max_file_bytes"),
    ({"compression": "lz4"}, "compression 'lz4' is not one of snappy, zstd"),
    ({"mcap": "no"}, "mcap must be true or false, got 'no'"),
    ({"dask_address": ""}, "dask_address (--dask-address) must be a scheduler address"),
])
def test_every_option_is_checked_when_made(kw, words):
    with pytest.raises(UsageError) as e:
        IngestOptions(**kw)
    assert words in str(e.value) and len(str(e.value).splitlines()) == 1


def test_checked_values_are_normalized_and_frozen():
    opts = IngestOptions(scene_every=4.0, max_file_bytes=5e6)
    assert (opts.scene_every, opts.max_file_bytes) == (4, 5_000_000)
    assert type(opts.scene_every) is int and type(opts.max_file_bytes) is int
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.scene_every = 0  # type: ignore[misc]
    assert IngestOptions.of({"scene_every": 3, "batch_dir": "x"}) == IngestOptions(scene_every=3)
    assert IngestOptions(**DEFAULTS.parameters()) == DEFAULTS


def test_the_worker_checks_options_given_by_name_before_reading(tmp_path):
    from pipeline.ingest.worker import ingest_file

    f = tmp_path / good_name(1)
    f.write_bytes(GOLDEN.read_bytes())
    with pytest.raises(UsageError, match="scene_every"):
        ingest_file(str(f), "b", Warehouse(tmp_path / "wh"), None, scene_every=0)
    assert not (tmp_path / "wh").exists()
    row = ingest_file(str(f), "b", Warehouse(tmp_path / "wh"), None, options=IngestOptions(mcap=False))
    assert row["status"] == "ingested" and row["mcap_path"] is None and row["parquet_path"]
