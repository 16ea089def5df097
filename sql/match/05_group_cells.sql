-- matches, step 5, group_cells: every sub-cell each group reaches (bins from_k..to_k per
-- side), and whether it is in the group's core: strictly inside every grasp's range.
-- input table: groups; parameter: $span (bins_per_range + 3)
with offsets as (
    select range as d from range($span)
)
select
    g.group_id, g.part,
    g.from_0 + a.d as bin_0, g.from_1 + b.d as bin_1, g.from_2 + c.d as bin_2,
    a.d > 0 and g.from_0 + a.d < g.to_0
        and b.d > 0 and g.from_1 + b.d < g.to_1
        and c.d > 0 and g.from_2 + c.d < g.to_2 as core
from groups as g, offsets as a, offsets as b, offsets as c
where g.from_0 + a.d <= g.to_0 and g.from_1 + b.d <= g.to_1 and g.from_2 + c.d <= g.to_2
