-- matches (the cover search), seen_sets: per searched grasp the set of parts it serves (its
-- own and every part it matches in) and its worst-part q (its own q or its worst match's,
-- whichever is lower), exact. A grasp of known_grasps (searched before, its matches not in
-- found) is known there, with its whole set: here it would look like a grasp serving its own
-- part alone at its own q.
-- input tables: searched, refs, found, members, known_grasps
with served as (
    select s.part, s.candidate, s.part as served_part, r.q
    from searched as s
    join refs as r
        on r.part = s.part and r.candidate = s.candidate
    anti join known_grasps as k
        on k.part = s.part and k.candidate = s.candidate
    union all
    select f.part, f.candidate, f.match_part as served_part, m.q
    from found as f
    join members as m
        on m.part = f.match_part and m.member_order = f.member_order
)

select part, candidate, list(served_part order by served_part) as parts, min(q) as worst_q
from served
group by part, candidate
