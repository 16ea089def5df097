"""What every stage shares: errors, the config schema, atomic run-folder storage, progress
and logs, mesh geometry, the similarity rule's numbers, the DuckDB helpers and where
per-part work runs. Imports nothing else of the pipeline."""
