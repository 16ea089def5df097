-- matches (n >= 4 clamps, the threshold loop), survivors: the grasps whose first probe
-- matched, searched next in every other part they reach.
-- input tables: first_probes, found
select p.part, p.candidate
from first_probes as p
semi join found as f
    on f.part = p.part and f.candidate = p.candidate and f.match_part = p.match_part
