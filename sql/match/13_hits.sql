-- matches, step 13 (one round), hits: for every open probe, the first member of its
-- list within ranks $lo..$hi that passes the exact test (exact_match); that member is its
-- best match. Two materialized steps come first:
-- - near: the pairs whose three sides and first three further distances (n >= 4 clamps,
--   scalars: near_match) match, cheap filters the test implies, from the few columns they
--   read (a join that carried every feature column, lists among them, through every pair
--   of the rank window cost 2.6x as much on brackets3 at 4 clamps);
-- - pairs: those pairs with the columns the exact test reads, so that it sees whole
--   vectors. Straight after the join its rows came a few at a time, and position_error, a
--   Python function, was called once per few rows (cell_hits on brackets3 at 4 clamps:
--   5,961 calls for 9,771 rows, 2.5 s against 0.14 s).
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
),
pairs as materialized (
    select
        n.part, n.candidate, n.match_part, l.member_order,
        r.side_0 as r_side_0, r.side_1 as r_side_1, r.side_2 as r_side_2,
        r.polar_0 as r_polar_0, r.azimuth_0 as r_azimuth_0, r.polar_1 as r_polar_1, r.azimuth_1 as r_azimuth_1,
        r.polar_2 as r_polar_2, r.azimuth_2 as r_azimuth_2,
        r.further_dist as r_further_dist, r.further_chirality as r_further_chirality,
        r.further_polar as r_further_polar, r.further_azimuth as r_further_azimuth,
        r.further_height as r_further_height, r.plane_x as r_plane_x, r.plane_y as r_plane_y,
        l.side_0, l.side_1, l.side_2, l.polar_0, l.azimuth_0, l.polar_1, l.azimuth_1, l.polar_2, l.azimuth_2,
        l.further_dist, l.further_chirality, l.further_polar, l.further_azimuth, l.further_height,
        l.plane_x, l.plane_y
    from near as n
    join refs as r
        on r.part = n.part and r.candidate = n.candidate
    join lists as l
        on l.group_id = n.group_id and l.match_part = n.match_part and l.list_rank = n.list_rank
       and l.list_rank between $lo and $hi
)
select part, candidate, match_part, min(member_order) as member_order
from pairs
where exact_match(
    r_side_0, r_side_1, r_side_2, r_polar_0, r_azimuth_0, r_polar_1, r_azimuth_1, r_polar_2, r_azimuth_2,
    r_further_dist, r_further_chirality, r_further_polar, r_further_azimuth, r_further_height, r_plane_x, r_plane_y,
    side_0, side_1, side_2, polar_0, azimuth_0, polar_1, azimuth_1, polar_2, azimuth_2,
    further_dist, further_chirality, further_polar, further_azimuth, further_height, plane_x, plane_y,
    $tol, $cos_cone, $pos_tol)
group by all
