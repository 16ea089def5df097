-- matches, step 1b: every occupied cell and sub-cell with its member count, the
-- member_order of its first member (see match_open), and (for a cell) its occupancy mask: bit sub is set when a member
-- lies in that sub-cell.
-- input view: member_table
with sub_cells as (
    select
        part, bin_0, bin_1, bin_2, fine_0, fine_1, fine_2, sub,
        count(*) as sub_count, min(member_order) as top_order
    from member_table
    group by all
)
select
    *,
    sum(sub_count) over cell as cell_count,
    bit_or(cast(1 as hugeint) << sub) over cell as occupancy
from sub_cells
window cell as (partition by part, bin_0, bin_1, bin_2)
