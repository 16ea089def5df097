-- cover, step 1, cover_candidates: the candidates the cover may choose, with their q: the
-- grasps the join searched. $searched = 'all': every candidate; 'contenders' (the join's
-- bounded mode, a grasp common to all parts found): those in matches; 'cover' (bounded
-- mode, none common: the grasps the minimum cover could need): those in matches and, per
-- part, its best searched grasp that matches nowhere (table singletons). After a descent
-- (pipeline.join.descent) the window's candidates so chosen and every candidate of its
-- leader, $leader (null when no descent ran).
-- input views: candidates, matches, singletons; parameters: $searched, $leader
with searched as (
    select c.part, c.candidate, c.q, c.level
    from candidates as c
    where $searched = 'all'
        or exists (select 1 from matches as m where m.part = c.part and m.candidate = c.candidate)
        or exists (select 1 from singletons as s where s.part = c.part and s.candidate = c.candidate)
)

select part, candidate, q
from searched
where $leader is null or level = 0
union all
select part, candidate, q
from candidates
where part = $leader and level > 0
