"""Stage 5, matches: the similarity join of the candidate grasp sets in DuckDB (its SQL is
the top-level ``sql/match/``), the descent below the window, and the join split into
ranges for a Ray cluster."""
