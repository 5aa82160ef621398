"""The ingest wing: a batch directory in, its games checked and stored.

``parameters`` (an ingest's parameters, checked before any work), ``batchdir`` (what a batch
directory holds), ``gamefile`` (one file: checks, parse, metadata), ``validate`` (row-level
domains), ``worker`` (the per-file job on a Dask worker), ``ingest_options`` (the options,
declared once), ``manifest`` (the record of every file), ``duplicates`` (one stored copy per
content), ``batch_report`` (a run's report), ``integrity`` (output checks), ``runlock`` (a
running ingest's lock) and ``doctor``.
"""
