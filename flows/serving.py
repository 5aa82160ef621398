"""Serve every deployment of ``flows/deployments.py`` (a long-running process).

Run it with ``PREFECT_API_URL`` pointing at the project's server (``ss2d server serve`` does
this); it polls the server for scheduled runs of its deployments and runs each one in a
subprocess. Stop it with SIGTERM (twice: Prefect's runner ignores the first while it drains)
or Ctrl-C; ``ss2d server stop`` does both.

The served warehouse is this process's ``$SS2D_WAREHOUSE`` (``ss2d server serve --warehouse W``
sets it), else ``<repo>/warehouse``, resolved to an absolute path here: every deployment's
default ``warehouse_root`` (``flows.deployments.warehouse_parameters``).
"""

from __future__ import annotations

import os


def served_warehouse() -> str:
    """The warehouse this process serves: ``$SS2D_WAREHOUSE`` or ``<repo>/warehouse``, absolute."""
    from pipeline.paths import Warehouse

    return str(Warehouse.at(None).root.expanduser().resolve())


def main() -> None:
    from prefect import serve

    from flows.deployments import all_deployments

    if not os.environ.get("PREFECT_API_URL"):
        raise SystemExit("PREFECT_API_URL is not set: start the server first (ss2d server start) "
                         "and export the URL it prints")
    serve(*all_deployments(served_warehouse()), limit=int(os.environ.get("SS2D_SERVE_LIMIT", "4")))


if __name__ == "__main__":  # the guard matters: flow runs start Dask process pools
    main()
