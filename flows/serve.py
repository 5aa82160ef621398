"""Serve every deployment of ``flows/deployments.py`` (a long-running process).

Run it with ``PREFECT_API_URL`` pointing at the project's server (``ss2d server serve`` does
this); it polls the server for scheduled runs of its deployments and runs each one in a
subprocess. Stop it with SIGTERM (twice: Prefect's runner ignores the first while it drains)
or Ctrl-C; ``ss2d server stop`` does both.
"""

from __future__ import annotations

import os


def main() -> None:
    from prefect import serve

    from flows.deployments import all_deployments

    if not os.environ.get("PREFECT_API_URL"):
        raise SystemExit("PREFECT_API_URL is not set: start the server first (ss2d server start) "
                         "and export the URL it prints")
    serve(*all_deployments(), limit=int(os.environ.get("SS2D_SERVE_LIMIT", "4")))


if __name__ == "__main__":  # the guard matters: flow runs start Dask process pools
    main()
