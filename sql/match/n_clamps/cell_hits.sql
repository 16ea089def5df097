-- matches (n >= 4 clamps), cell_hits (one round): for every probe, the best member of
-- ranks $lo..$hi of its open cells (cell_open, or with $first only each probe's cell of
-- the best top_order) that passes the exact test (exact_match). As in the hits (13_hits),
-- the pairs whose three sides and first three further distances match are found first
-- (near, from the scalar columns only: near_match), then joined to the columns the exact
-- test reads (pairs, so that it sees whole vectors); cell_members is ordered by
-- cell_rank, so the members of ranks $lo..$hi are read, not the table.
-- input tables: cell_open, refs, cell_members; parameters: $lo, $hi, $first,
-- $tol, $cos_cone, $pos_tol
with tested as (
    select *
    from cell_open
    qualify not $first or row_number() over (partition by part, candidate, match_part order by top_order) = 1
),
near as materialized (
    select o.part, o.candidate, o.match_part, o.cell_id, m.cell_rank
    from tested as o
    join refs as r
        on r.part = o.part and r.candidate = o.candidate
    join cell_members as m
        on m.cell_id = o.cell_id and m.cell_rank between $lo and $hi
    where near_match(r.side_0, r.side_1, r.side_2, r.further_dist_0, r.further_dist_1, r.further_dist_2,
                     m.side_0, m.side_1, m.side_2, m.further_dist_0, m.further_dist_1, m.further_dist_2, $tol)
),
pairs as materialized (
    select
        n.part, n.candidate, n.match_part, m.member_order,
        r.side_0 as r_side_0, r.side_1 as r_side_1, r.side_2 as r_side_2, r.polar_0 as r_polar_0,
        r.azimuth_0 as r_azimuth_0, r.polar_1 as r_polar_1, r.azimuth_1 as r_azimuth_1, r.polar_2 as r_polar_2,
        r.azimuth_2 as r_azimuth_2, r.further_dist as r_further_dist, r.further_chirality as r_further_chirality,
        r.further_polar as r_further_polar, r.further_azimuth as r_further_azimuth,
        r.further_height as r_further_height, r.plane_x as r_plane_x, r.plane_y as r_plane_y,
        m.side_0, m.side_1, m.side_2, m.polar_0, m.azimuth_0, m.polar_1, m.azimuth_1, m.polar_2, m.azimuth_2,
        m.further_dist, m.further_chirality, m.further_polar, m.further_azimuth, m.further_height
    from near as n
    join refs as r
        on r.part = n.part and r.candidate = n.candidate
    join cell_members as m
        on m.cell_id = n.cell_id and m.cell_rank = n.cell_rank and m.cell_rank between $lo and $hi
)
select part, candidate, match_part, min(member_order) as member_order
from pairs
where exact_match(
    r_side_0, r_side_1, r_side_2, r_polar_0, r_azimuth_0, r_polar_1, r_azimuth_1, r_polar_2, r_azimuth_2,
    r_further_dist, r_further_chirality, r_further_polar, r_further_azimuth, r_further_height, r_plane_x, r_plane_y,
    side_0, side_1, side_2, polar_0, azimuth_0, polar_1, azimuth_1, polar_2, azimuth_2,
    further_dist, further_chirality, further_polar, further_azimuth, further_height, null, null,
    $tol, $cos_cone, $pos_tol)
group by all
