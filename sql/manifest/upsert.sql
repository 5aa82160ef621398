-- upsert: insert or replace manifest rows (key: batch_id, source_name) from the Arrow table
-- registered as _manifest_upsert, which holds every column of the manifest (pipeline.ingest.manifest.upsert).
insert or replace into manifest by name
select * from _manifest_upsert
