-- matches, step 4, groups: per group of references, the bins it reaches, the union of
-- its members' match boxes (low_k..high_k, widened by 1e-9 so rounding only keeps a
-- member) and the range of each clamp axis's polar angle over its grasps; for n >= 4
-- clamps also the union of the ranges of its grasps' further_sum (the sum of the further
-- distances: a match has every one within +-tol, so its sum too; null for n = 3). With
-- matches.position_tolerance_mm the side ranges narrow to it (range_low, range_high).
-- input table: refs; parameters: $tol, $pos_tol
select
    group_id, part,
    any_value(from_0) as from_0, any_value(to_0) as to_0,
    any_value(from_1) as from_1, any_value(to_1) as to_1,
    any_value(from_2) as from_2, any_value(to_2) as to_2,
    count(*) as ref_count,
    min(range_low(side_0, $tol, $pos_tol)) * (1 - 1e-9) as low_0,
    max(range_high(side_0, $tol, $pos_tol)) * (1 + 1e-9) as high_0,
    min(range_low(side_1, $tol, $pos_tol)) * (1 - 1e-9) as low_1,
    max(range_high(side_1, $tol, $pos_tol)) * (1 + 1e-9) as high_1,
    min(range_low(side_2, $tol, $pos_tol)) * (1 - 1e-9) as low_2,
    max(range_high(side_2, $tol, $pos_tol)) * (1 + 1e-9) as high_2,
    min(further_sum) * (1 - $tol) * (1 - 1e-9) as further_low,
    max(further_sum) * (1 + $tol) * (1 + 1e-9) as further_high,
    min(polar_0) as polar_lo_0, max(polar_0) as polar_hi_0,
    min(polar_1) as polar_lo_1, max(polar_1) as polar_hi_1,
    min(polar_2) as polar_lo_2, max(polar_2) as polar_hi_2
from refs
group by group_id, part
