-- matches, step 16 (cover mode), common: the $keep-th highest exact worst-part q among the
-- searched grasps that match in every other part (null when fewer do); $keep is 1 when
-- the cover ranks by q, more when it ranks the top grasps by their physics.
-- input tables: found, members, refs; parameters: $others, $keep
with worst as (
    select f.part, f.candidate, min(m.q) as match_worst
    from found as f
    join members as m
        on m.part = f.match_part and m.member_order = f.member_order
    group by all
    having count(*) = $others
),

common as (
    select least(r.q, w.match_worst) as worst_q
    from worst as w
    join refs as r
        on r.part = w.part and r.candidate = w.candidate
)

select worst_q
from common
order by worst_q desc
limit 1 offset $keep - 1
