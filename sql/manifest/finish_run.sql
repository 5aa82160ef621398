-- finish_run: an ingest run marked finished, with its counts (one per status of
-- pipeline.ingest.manifest.Status, a test keeps them in step), its totals and its report.
update ingest_runs
set
    finished_at = $finished_at,
    files_seen = $files_seen,
    ingested = $ingested,
    unchanged = $unchanged,
    replaced = $replaced,
    repaired = $repaired,
    kept = $kept,
    quarantined = $quarantined,
    duplicate = $duplicate,
    failed = $failed,
    skipped = $skipped,
    rows = $rows,
    bytes_in = $bytes_in,
    bytes_out = $bytes_out,
    wall_s = $wall_s,
    report_json = $report_json
where flow_run_id = $flow_run_id
