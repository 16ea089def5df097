-- matches (the cover search), reach_sets: per reference grasp the parts it may serve, as one
-- bitstring over $parts (bit i: the part $parts[i + 1]): its own part and every other part
-- its group reaches where a member in reach can pass its axis test (the parts of its rows of
-- step 7, bounds). One row per grasp, not one per grasp and part: 40 mixed-size plates have
-- 5.2 million grasps and 108 million such pairs. Its group (range_id: the split join's range,
-- 0 in one process; group_id) keys group_tops.
-- input tables: refs, reach; parameters: $parts, $cone_deg, $range_id
with reached as (
    select r.part, r.candidate, r.q, r.group_id, t.match_part as served_part
    from refs as r
    join reach as t
        on t.group_id = r.group_id
    where axes_within(r.polar_0, r.polar_0, r.polar_1, r.polar_1, r.polar_2, r.polar_2,
                      t.polar_lo_0, t.polar_hi_0, t.polar_lo_1, t.polar_hi_1, t.polar_lo_2, t.polar_hi_2, $cone_deg)
    union all
    select part, candidate, q, group_id, part as served_part
    from refs
)

select
    part, candidate, any_value(q) as q, $range_id::integer as range_id, any_value(group_id) as group_id,
    bitstring_agg(list_position($parts, served_part) - 1, 0, len($parts) - 1) as parts
from reached
group by part, candidate
