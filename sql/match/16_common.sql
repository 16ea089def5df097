-- matches, step 16 (bounded mode), common: every searched grasp that matches in every
-- other part, with its exact worst-part q (its own q or its worst match's, whichever is
-- lower).
-- input tables: found, members, refs; parameter: $others
with serving as (
    select f.part, f.candidate, min(m.q) as match_worst
    from found as f
    join members as m
        on m.part = f.match_part and m.member_order = f.member_order
    group by all
    having count(*) = $others
)

select s.part, s.candidate, least(r.q, s.match_worst) as worst_q
from serving as s
join refs as r
    on r.part = s.part and r.candidate = s.candidate
