-- matches (descent), ref_features: the canonical view of every candidate of part $part
-- (the descent's leader) in levels $lo..$hi, the grasps searched.
-- input view: features; parameters: $part, $lo, $hi
select *
from features
where view = 0 and part = $part and level between $lo and $hi
