-- matches (the cover search), seen_sets: per searched grasp the set of parts it serves (its
-- own and every part it matches in) and its worst-part q (its own q or its worst match's,
-- whichever is lower), exact.
-- input tables: searched, refs, found, members
with served as (
    select s.part, s.candidate, s.part as served_part, r.q
    from searched as s
    join refs as r
        on r.part = s.part and r.candidate = s.candidate
    union all
    select f.part, f.candidate, f.match_part as served_part, m.q
    from found as f
    join members as m
        on m.part = f.match_part and m.member_order = f.member_order
)

select part, candidate, list(served_part order by served_part) as parts, min(q) as worst_q
from served
group by part, candidate
