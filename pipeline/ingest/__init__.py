"""The ingest wing: a batch directory in, its games checked and stored.

``batchdir`` (what a batch directory holds), ``gamefile`` (one file: checks, parse, metadata),
``validate`` (row-level domains), ``worker`` (the per-file job on a Dask worker),
``ingest_options`` (the options, declared once), ``manifest`` (the record of every file),
``integrity`` (output checks), ``runlock`` (a running ingest's lock) and ``doctor``.
"""
