-- matches, step 6, reach: per group and other part, the best member of the sub-cells the
-- group reaches (union_top: no match of any of its grasps can be better) and of its core,
-- the sub-cells strictly inside every grasp's range (core_top: a member inside every
-- grasp's side range, so usually a match; null when the core is empty), and the polar
-- angle ranges of every member in reach (polar_lo_k..polar_hi_k).
-- input tables: group_cells, sub_cells
select
    c.group_id, s.part as match_part,
    min(s.top_order) filter (where c.core) as core_top,
    min(s.top_order) as union_top,
    min(s.polar_lo_0) as polar_lo_0, max(s.polar_hi_0) as polar_hi_0,
    min(s.polar_lo_1) as polar_lo_1, max(s.polar_hi_1) as polar_hi_1,
    min(s.polar_lo_2) as polar_lo_2, max(s.polar_hi_2) as polar_hi_2
from group_cells as c
join sub_cells as s
    on s.bin_0 = c.bin_0 and s.bin_1 = c.bin_1 and s.bin_2 = c.bin_2 and s.part <> c.part
group by all
