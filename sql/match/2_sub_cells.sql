-- matches, step 2, sub_cells: every occupied sub-cell of every part, with its member
-- count and its best member (top_order, the smallest member_order).
-- input table: members
select part, bin_0, bin_1, bin_2, count(*) as member_count, min(member_order) as top_order
from members
group by all
