-- matches, step 12, beyond: the probes whose list held no match although the core was
-- not empty (the core's best members failed this grasp's axis test): their best match,
-- if any, is worse than core_top, so every member in reach past core_top is tested.
-- input tables: probes, found, groups, members, refs; parameters: $span, $tol, $cos_cone
with pending as (
    select p.*
    from probes as p
    anti join found as f
        on f.part = p.part and f.candidate = p.candidate and f.match_part = p.match_part
    where p.core_top is not null
),
offsets as (
    select range as d from range($span)
),
cells as (
    select
        p.part, p.candidate, p.match_part, p.core_top,
        g.low_0, g.high_0, g.low_1, g.high_1, g.low_2, g.high_2,
        g.from_0 + a.d as bin_0, g.from_1 + b.d as bin_1, g.from_2 + c.d as bin_2
    from pending as p
    join groups as g
        on g.group_id = p.group_id,
    offsets as a, offsets as b, offsets as c
    where g.from_0 + a.d <= g.to_0 and g.from_1 + b.d <= g.to_1 and g.from_2 + c.d <= g.to_2
)
select c.part, c.candidate, c.match_part, min(m.member_order) as member_order
from cells as c
join members as m
    on m.part = c.match_part and m.bin_0 = c.bin_0 and m.bin_1 = c.bin_1 and m.bin_2 = c.bin_2
join refs as r
    on r.part = c.part and r.candidate = c.candidate
where m.member_order > c.core_top
  and grasp_match(
    r.side_0, r.side_1, r.side_2, r.polar_0, r.azimuth_0, r.polar_1, r.azimuth_1, r.polar_2, r.azimuth_2,
    m.side_0, m.side_1, m.side_2, m.polar_0, m.azimuth_0, m.polar_1, m.azimuth_1, m.polar_2, m.azimuth_2,
    $tol, $cos_cone)
group by all
