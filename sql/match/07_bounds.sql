-- matches, step 7, bounds: per reference grasp of q at least $q_lo and other part it
-- reaches, what the group's summary proves without a search: q_max, the q of the best
-- member in reach (no match is better), and whether the core's best member is a match
-- (core_match, exact test), with its q (core_q: the best match is at least this good). A
-- part where no member in reach can pass the axis test (axes_within) is not reached.
-- (with $every_grasp false only the grasps whose group reaches all $others other parts: the
-- only ones step 8 keeps)
-- input tables: refs, reach, members; parameters: $tol, $cos_cone, $cone_deg, $pos_tol, $q_lo,
-- $every_grasp, $others
select
    r.part, r.candidate, r.q, t.match_part, r.group_id,
    u.q as q_max,
    t.core_top,
    coalesce(exact_match(
        r.side_0, r.side_1, r.side_2, r.polar_0, r.azimuth_0, r.polar_1, r.azimuth_1, r.polar_2, r.azimuth_2,
        r.further_dist, r.further_chirality, r.further_polar, r.further_azimuth, r.further_height, r.plane_x, r.plane_y,
        k.side_0, k.side_1, k.side_2, k.polar_0, k.azimuth_0, k.polar_1, k.azimuth_1, k.polar_2, k.azimuth_2,
        k.further_dist, k.further_chirality, k.further_polar, k.further_azimuth, k.further_height, k.plane_x, k.plane_y,
        $tol, $cos_cone, $pos_tol), false) as core_match,
    k.q as core_q
from refs as r
join reach as t
    on t.group_id = r.group_id
join members as u
    on u.part = t.match_part and u.member_order = t.union_top
left join members as k
    on k.part = t.match_part and k.member_order = t.core_top
where r.q >= $q_lo
  and ($every_grasp or r.group_id in (select group_id from reach group by group_id having count(*) = $others))
  and axes_within(r.polar_0, r.polar_0, r.polar_1, r.polar_1, r.polar_2, r.polar_2,
                  t.polar_lo_0, t.polar_hi_0, t.polar_lo_1, t.polar_hi_1, t.polar_lo_2, t.polar_hi_2, $cone_deg)
