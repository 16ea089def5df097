"""Stage 8 and the ways to read a run: the HTML report with its figures and 3D view, the
read-only SQL session and the polars API."""
