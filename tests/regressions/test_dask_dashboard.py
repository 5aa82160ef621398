"""Issue 13: the LocalCluster of an ingest served its Dask dashboard on every interface, without
authentication. Now it serves none unless asked, and then on 127.0.0.1 only, with its address."""

from __future__ import annotations

import urllib.error
import urllib.request

import psutil
import pytest

pytestmark = pytest.mark.timeout(180)

LOOPBACK = ("127.0.0.1", "::1")


def _listening() -> set[tuple[str, int]]:
    return {(c.laddr.ip, c.laddr.port) for c in psutil.Process().net_connections(kind="tcp")
            if c.status == psutil.CONN_LISTEN}


@pytest.mark.parametrize("dashboard", [False, True])
def test_local_cluster_listens_on_loopback_only(dashboard):
    from flows.ingest import _open_client

    before = _listening()
    client, cluster = _open_client(None, 1, dashboard=dashboard)
    try:
        opened = _listening() - before
        assert opened, "the scheduler listens somewhere"
        assert all(ip in LOOPBACK for ip, _ in opened), f"not on loopback: {sorted(opened)}"
        link = client.dashboard_link
        assert link.startswith("http://127.0.0.1:") and int(link.split(":")[2].split("/")[0]) in {p for _, p in opened}
        try:
            with urllib.request.urlopen(link, timeout=10) as r:
                status = r.status
        except urllib.error.HTTPError as exc:
            status = exc.code
        assert (status == 200) == dashboard, f"dashboard page answered {status}"
    finally:
        client.close()
        cluster.close()


def test_cli_option_documented():
    from cli.main import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices["ingest"]
    assert "--dashboard" in sub.format_help()
