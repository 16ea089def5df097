-- matches (n >= 4 clamps, the threshold loop), first_probes: one probe per grasp being
-- searched, in the part where it is likeliest to have no match (an empty core first, then
-- the worst best member in its core: the largest core_top; ties: the part name), for the
-- grasps that still have a probe in every other part (one the distance key rules out
-- cannot be common). A grasp that fails there serves not every part.
-- input table: probes; parameter: $others (the number of other parts)
select part, candidate, group_id, match_part, core_top
from probes
qualify count(*) over (partition by part, candidate) = $others
    and row_number() over (partition by part, candidate
                           order by core_top is not null, core_top desc, match_part) = 1
