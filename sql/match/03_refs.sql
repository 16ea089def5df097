-- matches, step 3, refs: every reference grasp (view 0 of a candidate) with the bins its
-- match range reaches per side (from_k..to_k) and its group: the references of one part
-- that reach the same bins share one group_id (numbered in the order of those bins), so
-- the work per sub-cell is done once per group, not once per grasp. Only the references
-- whose first side's range starts in bins $from_lo..$from_hi (every one, unless the join is
-- split into ranges, pipeline.join.split).
-- plane_x, plane_y: as in members (01_members). further_dist_0..2: as in the lists (11_lists).
-- input view: ref_features (the candidates searched); parameters: $tol, $u, $pos_tol, $from_lo, $from_hi
with reaching as (
    select
        part, candidate, q,
        side_0, side_1, side_2, polar_0, azimuth_0, polar_1, azimuth_1, polar_2, azimuth_2,
        further_dist, further_chirality, further_polar, further_azimuth, further_height,
        list_sum(further_dist) as further_sum,
        further_dist[1] as further_dist_0, further_dist[2] as further_dist_1, further_dist[3] as further_dist_2,
        plane_x(side_0, side_1, side_2, further_dist, $pos_tol) as plane_x,
        plane_y(side_0, side_1, side_2, further_dist, $pos_tol) as plane_y,
        bin_from(side_0, $tol, $u) as from_0, bin_to(side_0, $tol, $u) as to_0,
        bin_from(side_1, $tol, $u) as from_1, bin_to(side_1, $tol, $u) as to_1,
        bin_from(side_2, $tol, $u) as from_2, bin_to(side_2, $tol, $u) as to_2
    from ref_features
    where view = 0 and bin_from(side_0, $tol, $u) between $from_lo and $from_hi
),
-- the groups numbered over their distinct bins: a sort of those, not of every reference
-- (as dense_rank over the references it gave the same ids, sorting 8M wide rows on 40 parts)
groups as (
    select
        part, from_0, to_0, from_1, to_1, from_2, to_2,
        row_number() over (order by part, from_0, to_0, from_1, to_1, from_2, to_2) as group_id
    from (select distinct part, from_0, to_0, from_1, to_1, from_2, to_2 from reaching)
)
select r.*, g.group_id
from reaching as r
join groups as g using (part, from_0, to_0, from_1, to_1, from_2, to_2)
