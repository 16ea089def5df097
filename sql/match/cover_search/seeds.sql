-- matches (the cover search), seeds: the best grasp (highest q; ties: the smaller candidate
-- id) of every part none of whose grasps was searched, so that every part has a grasp
-- serving it and the cover search starts from a cover.
-- input tables: refs, searched
select r.part, r.candidate
from refs as r
anti join searched as s
    on s.part = r.part
qualify row_number() over (partition by r.part order by r.q desc, r.candidate) = 1
