"""Prefect binds its console log handler to the ``sys.stderr`` of the moment it sets logging up:
at ``import prefect``, and again when a module defining flows is first imported. The tests here
call ``flows.cli.main`` under ``capsys``, whose buffer closes with the test; importing those
modules here, at collection, keeps the handler on pytest's session-long stream (otherwise a
later test's flow logs to a closed file)."""

import flows.build_training  # noqa: F401
import flows.ingest  # noqa: F401
