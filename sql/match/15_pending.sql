-- matches, step 15, pending: the probes asked whose first-level list held no match although
-- the core was not empty: the core's best members failed this grasp's axis test, so its
-- best match, if any, is worse than core_top and is searched in the second-level list.
-- input tables: asked (the probes of this search), found
select p.*
from asked as p
anti join found as f
    on f.part = p.part and f.candidate = p.candidate and f.match_part = p.match_part
where p.core_top is not null
