-- matches, step 11, lists: per group and other part of the probes asked at this level,
-- the members inside the group's union box, ranked by member_order. Level 1: members no
-- worse than core_top (every member when the core is empty); a grasp of the group whose
-- best match is at least as good as core_top finds it there after every better member
-- of its range, so the first list member that passes the exact test is its best.
-- Level 2: the members worse than core_top, for the pending probes. Sub-cells whose best
-- member cannot be in the level, and sub-cells and members whose axes no grasp of the
-- group can match (polar ranges), are left out: no grasp of the group could match them.
-- further_dist_0..2: the first three further distances as scalars (contact 3's to contacts
-- 0, 1, 2; null for n = 3), which the hits compare before the exact test (further_near).
-- input tables: asked, groups, group_cells, sub_cells, members; parameters: $level, $cone_deg
with wanted as (
    select distinct group_id, match_part, core_top
    from asked
),
cells as (
    select
        w.group_id, w.match_part, w.core_top,
        g.low_0, g.high_0, g.low_1, g.high_1, g.low_2, g.high_2, g.further_low, g.further_high,
        g.polar_lo_0, g.polar_hi_0, g.polar_lo_1, g.polar_hi_1, g.polar_lo_2, g.polar_hi_2,
        x.bin_0, x.bin_1, x.bin_2
    from wanted as w
    join groups as g
        on g.group_id = w.group_id
    join group_cells as x
        on x.group_id = w.group_id
),
useful as (
    select c.*
    from cells as c
    join sub_cells as s
        on s.part = c.match_part and s.bin_0 = c.bin_0 and s.bin_1 = c.bin_1 and s.bin_2 = c.bin_2
    where ($level = 2 or c.core_top is null or s.top_order <= c.core_top)
      and axes_within(c.polar_lo_0, c.polar_hi_0, c.polar_lo_1, c.polar_hi_1, c.polar_lo_2, c.polar_hi_2,
                      s.polar_lo_0, s.polar_hi_0, s.polar_lo_1, s.polar_hi_1, s.polar_lo_2, s.polar_hi_2, $cone_deg)
)
select
    c.group_id, c.match_part,
    m.member_order,
    m.side_0, m.side_1, m.side_2, m.polar_0, m.azimuth_0, m.polar_1, m.azimuth_1, m.polar_2, m.azimuth_2,
    m.further_dist, m.further_chirality, m.further_polar, m.further_azimuth, m.further_height, m.further_sum,
    m.further_dist[1] as further_dist_0, m.further_dist[2] as further_dist_1, m.further_dist[3] as further_dist_2,
    m.plane_x, m.plane_y,
    row_number() over (partition by c.group_id, c.match_part order by m.member_order) as list_rank
from useful as c
join members as m
    on m.part = c.match_part and m.bin_0 = c.bin_0 and m.bin_1 = c.bin_1 and m.bin_2 = c.bin_2
where (case when $level = 1 then c.core_top is null or m.member_order <= c.core_top
            else m.member_order > c.core_top end)
  and m.side_0 between c.low_0 and c.high_0
  and m.side_1 between c.low_1 and c.high_1
  and m.side_2 between c.low_2 and c.high_2
  and (c.further_low is null or m.further_sum between c.further_low and c.further_high)
  and axes_within(c.polar_lo_0, c.polar_hi_0, c.polar_lo_1, c.polar_hi_1, c.polar_lo_2, c.polar_hi_2,
                  m.polar_0, m.polar_0, m.polar_1, m.polar_1, m.polar_2, m.polar_2, $cone_deg)
