-- matches (n >= 4 clamps, the threshold loop), refuted_here: every first probe with no
-- match (no row in found): its grasp serves not every part; the Python layer adds these
-- rows to ruled_out, and the grasp is not searched further until the cover search.
-- input tables: first_probes, found
select p.part, p.candidate, p.match_part
from first_probes as p
anti join found as f
    on f.part = p.part and f.candidate = p.candidate and f.match_part = p.match_part
