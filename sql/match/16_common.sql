-- matches, step 16 (cover mode), common: the highest exact worst-part q among the
-- searched grasps that match in every other part (null when none does).
-- input tables: found, members, refs; parameter: $others
with worst as (
    select f.part, f.candidate, min(m.q) as match_worst
    from found as f
    join members as m
        on m.part = f.match_part and m.member_order = f.member_order
    group by all
    having count(*) = $others
)
select max(least(r.q, w.match_worst)) as worst_q
from worst as w
join refs as r
    on r.part = w.part and r.candidate = w.candidate
