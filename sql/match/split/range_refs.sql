-- matches split into ranges (pipeline.join.split), on the driver, range_refs: every reference
-- grasp (a candidate) with its q and the first bin its first side's range reaches (from_0,
-- as in step 3), which names the range that searches it.
-- input view: candidates; parameters: $tol, $u
select part, candidate, q, bin_from(side_0, $tol, $u) as from_0
from candidates
