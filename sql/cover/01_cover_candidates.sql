-- cover, step 1, cover_candidates: the candidates the cover may choose, with their q: the
-- grasps the join searched. $searched = 'all': every candidate; 'contenders' (the join's
-- bounded mode): those in matches; after a descent (pipeline.join.descent) the window's
-- candidates and those of its leader, $leader (null when no descent ran).
-- input views: candidates, matches; parameters: $searched, $leader
select c.part, c.candidate, c.q
from candidates as c
where case
    when $leader is not null then c.level = 0 or c.part = $leader
    when $searched = 'all' then true
    else exists (select 1 from matches as m where m.part = c.part and m.candidate = c.candidate)
end
