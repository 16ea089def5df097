-- matches, before step 11, list_estimate: the members step 11's lists will hold at this
-- level, estimated before they are built. Per sub-cell a group reaches at this level
-- (step 11's useful cells): its member count times the share of the sub-cell inside the
-- group's union box, side by side, as if its members were spread evenly over the log of
-- each side in their bin (bin_share), times the share of its members the level takes
-- (level 1: member_order <= core_top, level 2: the rest; ordered_share). The members'
-- further_sum and axis tests are not applied, so the estimate errs high where they cut.
-- One row: members.
-- input tables: asked, groups, group_cells, sub_cells; parameters: $level, $cone_deg, $u
with wanted as (
    select distinct group_id, match_part, core_top
    from asked
),
useful as (
    select
        s.member_count,
        bin_share(g.low_0, g.high_0, x.bin_0, $u) * bin_share(g.low_1, g.high_1, x.bin_1, $u)
            * bin_share(g.low_2, g.high_2, x.bin_2, $u) as inside,
        case when w.core_top is null then (case when $level = 1 then 1.0 else 0.0 end)
             when $level = 1 then ordered_share(w.core_top, s.top_order, s.last_order)
             else 1.0 - ordered_share(w.core_top, s.top_order, s.last_order)
        end as taken
    from wanted as w
    join groups as g
        on g.group_id = w.group_id
    join group_cells as x
        on x.group_id = w.group_id
    join sub_cells as s
        on s.part = w.match_part and s.bin_0 = x.bin_0 and s.bin_1 = x.bin_1 and s.bin_2 = x.bin_2
    where ($level = 2 or w.core_top is null or s.top_order <= w.core_top)
      and axes_within(g.polar_lo_0, g.polar_hi_0, g.polar_lo_1, g.polar_hi_1, g.polar_lo_2, g.polar_hi_2,
                      s.polar_lo_0, s.polar_hi_0, s.polar_lo_1, s.polar_hi_1, s.polar_lo_2, s.polar_hi_2, $cone_deg)
)
select coalesce(sum(member_count * inside * taken), 0.0) as members
from useful
