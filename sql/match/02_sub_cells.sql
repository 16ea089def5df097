-- matches, step 2, sub_cells: every occupied sub-cell of every part, with its member
-- count, its best member (top_order, the smallest member_order) and its last (last_order,
-- for the lists' size estimate) and the range of each clamp axis's polar angle over its
-- members (polar_lo_k..polar_hi_k).
-- input table: members
select
    part, bin_0, bin_1, bin_2, count(*) as member_count, min(member_order) as top_order,
    max(member_order) as last_order,
    min(polar_0) as polar_lo_0, max(polar_0) as polar_hi_0,
    min(polar_1) as polar_lo_1, max(polar_1) as polar_hi_1,
    min(polar_2) as polar_lo_2, max(polar_2) as polar_hi_2
from members
group by all
