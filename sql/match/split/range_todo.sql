-- matches split into ranges (pipeline.join.split), on the driver, range_todo: the grasps of
-- table todo whose range is $lo..$hi (from_0, the first bin of their first side's range),
-- the share of one range's actor.
-- input tables: todo, range_refs; parameters: $lo, $hi
select t.part, t.candidate
from todo as t
join range_refs as r
    on r.part = t.part and r.candidate = t.candidate
where r.from_0 between $lo and $hi
