-- matches, step 13 (one round), hits: for every open probe, the first member of its
-- list within ranks $lo..$hi that passes the exact test (exact_match); that member is its
-- best match. For n >= 4 clamps the further distances' sums are compared first, a cheap
-- filter the test implies (a scalar: every further distance within +-tol puts the sum
-- within +-tol, with 1e-9 for rounding).
-- input tables: open, refs, lists; parameters: $lo, $hi, $tol, $cos_cone, $pos_tol
select o.part, o.candidate, o.match_part, min(l.member_order) as member_order
from open as o
join refs as r
    on r.part = o.part and r.candidate = o.candidate
join lists as l
    on l.group_id = o.group_id and l.match_part = o.match_part and l.list_rank between $lo and $hi
where (r.further_sum is null or abs(l.further_sum - r.further_sum) <= $tol * r.further_sum * (1 + 1e-9))
  and exact_match(
    r.side_0, r.side_1, r.side_2, r.polar_0, r.azimuth_0, r.polar_1, r.azimuth_1, r.polar_2, r.azimuth_2,
    r.further_dist, r.further_chirality, r.further_polar, r.further_azimuth, r.further_height, r.plane_x, r.plane_y,
    l.side_0, l.side_1, l.side_2, l.polar_0, l.azimuth_0, l.polar_1, l.azimuth_1, l.polar_2, l.azimuth_2,
    l.further_dist, l.further_chirality, l.further_polar, l.further_azimuth, l.further_height, l.plane_x, l.plane_y,
    $tol, $cos_cone, $pos_tol)
group by all
