-- matches split into ranges (pipeline.join.split), on the driver, range_found: the rows of
-- table found (the best matches) of the grasps whose range is $lo..$hi, the share of one
-- range's actor for step 17.
-- input tables: found, range_refs; parameters: $lo, $hi
select f.part, f.candidate, f.match_part, f.member_order
from found as f
join range_refs as r
    on r.part = f.part and r.candidate = f.candidate
where r.from_0 between $lo and $hi
