-- matches, step 13 (one round), hits: for every open probe, the first member of its
-- list within ranks $lo..$hi that passes the exact test (exact_match); that member is its
-- best match. The pairs whose three sides and first three further distances (n >= 4
-- clamps, scalars: near_match) match are found first, cheap filters the test implies,
-- from the few columns they read (near, materialized: a join that carried every feature
-- column, lists among them, through every pair of the rank window cost 2.6x as much on
-- brackets3 at 4 clamps); only those pairs get the exact test.
-- input tables: open, refs, lists; parameters: $lo, $hi, $tol, $cos_cone, $pos_tol
with near as materialized (
    select o.part, o.candidate, o.match_part, o.group_id, l.list_rank
    from open as o
    join refs as r
        on r.part = o.part and r.candidate = o.candidate
    join lists as l
        on l.group_id = o.group_id and l.match_part = o.match_part and l.list_rank between $lo and $hi
    where near_match(r.side_0, r.side_1, r.side_2, r.further_dist_0, r.further_dist_1, r.further_dist_2,
                     l.side_0, l.side_1, l.side_2, l.further_dist_0, l.further_dist_1, l.further_dist_2, $tol)
)
select n.part, n.candidate, n.match_part, min(l.member_order) as member_order
from near as n
join refs as r
    on r.part = n.part and r.candidate = n.candidate
join lists as l
    on l.group_id = n.group_id and l.match_part = n.match_part and l.list_rank = n.list_rank
   and l.list_rank between $lo and $hi
where exact_match(
    r.side_0, r.side_1, r.side_2, r.polar_0, r.azimuth_0, r.polar_1, r.azimuth_1, r.polar_2, r.azimuth_2,
    r.further_dist, r.further_chirality, r.further_polar, r.further_azimuth, r.further_height, r.plane_x, r.plane_y,
    l.side_0, l.side_1, l.side_2, l.polar_0, l.azimuth_0, l.polar_1, l.azimuth_1, l.polar_2, l.azimuth_2,
    l.further_dist, l.further_chirality, l.further_polar, l.further_azimuth, l.further_height, l.plane_x, l.plane_y,
    $tol, $cos_cone, $pos_tol)
group by all
