-- matches (the cover search), singletons: per part its best searched grasp that matches in
-- no other part (highest q; ties: the smaller candidate id), which the cover needs as the
-- part's grasp for itself alone (matches has no row for it). A grasp of known_grasps
-- matches somewhere.
-- input tables: searched, found, refs, known_grasps
select s.part, s.candidate
from searched as s
join refs as r
    on r.part = s.part and r.candidate = s.candidate
anti join found as f
    on f.part = s.part and f.candidate = s.candidate
anti join known_grasps as k
    on k.part = s.part and k.candidate = s.candidate
qualify row_number() over (partition by s.part order by r.q desc, s.candidate) = 1
