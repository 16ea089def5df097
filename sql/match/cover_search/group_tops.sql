-- matches (the cover search), group_tops: per group and other part it reaches, q_max, the q
-- of the best member in reach (no match of the group's grasps there is better: step 7's
-- q_max), with the part's bit in reach_sets.
-- input tables: reach, members; parameters: $parts, $range_id
select
    $range_id::integer as range_id, t.group_id, list_position($parts, t.match_part) - 1 as bit, u.q as q_max
from reach as t
join members as u
    on u.part = t.match_part and u.member_order = t.union_top
