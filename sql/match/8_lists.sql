-- matches, step 8, lists: per group (of the grasps being searched) and other part, every
-- member inside the group's union box whose member_order is at most core_top (every one
-- when the core is empty), ranked by member_order. A grasp of the group whose best match
-- is at least as good as core_top finds that match in this list, after every better
-- member of its range: so the first list member that passes the exact test is its best.
-- Sub-cells whose best member is worse than core_top are skipped before any member is read.
-- input tables: todo, refs, groups, reach, sub_cells, members; parameter: $span
with wanted as (
    select distinct t.group_id, t.match_part, t.core_top
    from todo as o
    join refs as r
        on r.part = o.part and r.candidate = o.candidate
    join reach as t
        on t.group_id = r.group_id
),
offsets as (
    select range as d from range($span)
),
cells as (
    select
        w.group_id, w.match_part, w.core_top,
        g.low_0, g.high_0, g.low_1, g.high_1, g.low_2, g.high_2,
        g.from_0 + a.d as bin_0, g.from_1 + b.d as bin_1, g.from_2 + c.d as bin_2
    from wanted as w
    join groups as g
        on g.group_id = w.group_id,
    offsets as a, offsets as b, offsets as c
    where g.from_0 + a.d <= g.to_0 and g.from_1 + b.d <= g.to_1 and g.from_2 + c.d <= g.to_2
),
useful as (
    select c.*
    from cells as c
    join sub_cells as s
        on s.part = c.match_part and s.bin_0 = c.bin_0 and s.bin_1 = c.bin_1 and s.bin_2 = c.bin_2
    where c.core_top is null or s.top_order <= c.core_top
)
select
    c.group_id, c.match_part,
    m.member_order, m.candidate as match_candidate, m.view as match_view, m.q as match_q,
    m.side_0, m.side_1, m.side_2, m.polar_0, m.azimuth_0, m.polar_1, m.azimuth_1, m.polar_2, m.azimuth_2,
    row_number() over (partition by c.group_id, c.match_part order by m.member_order) as list_rank
from useful as c
join members as m
    on m.part = c.match_part and m.bin_0 = c.bin_0 and m.bin_1 = c.bin_1 and m.bin_2 = c.bin_2
where (c.core_top is null or m.member_order <= c.core_top)
  and m.side_0 between c.low_0 and c.high_0
  and m.side_1 between c.low_1 and c.high_1
  and m.side_2 between c.low_2 and c.high_2
