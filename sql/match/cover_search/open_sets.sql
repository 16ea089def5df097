-- matches (the cover search), open_sets: per grasp not yet searched the most it can serve, a
-- bitstring over $parts as in reach_sets: kind 'any', its reach_sets parts; kind 'top' (only a
-- grasp whose own q is at least $threshold, the best cover's worst-part q), its own part and
-- those of the others whose q_max (group_tops) is at least $threshold (a match below it would
-- make it worth less). A part where the grasp is known to have no match (ruled_out) is not
-- reached.
-- input tables: reach_sets, searched, ruled_out, group_tops; parameters: $parts, $threshold
with ruled as (
    select part, candidate, bitstring_agg(list_position($parts, match_part) - 1, 0, len($parts) - 1) as parts
    from ruled_out
    group by part, candidate
),

open_any as (
    select
        s.part, s.candidate, s.q, s.range_id, s.group_id,
        case when x.parts is null then s.parts else s.parts & ~x.parts end as parts
    from reach_sets as s
    anti join searched as d
        on d.part = s.part and d.candidate = s.candidate
    left join ruled as x
        on x.part = s.part and x.candidate = s.candidate
),

tops as (
    select range_id, group_id, bitstring_agg(bit, 0, len($parts) - 1) as parts
    from group_tops
    where q_max >= $threshold
    group by range_id, group_id
)

select part, candidate, q, 'any' as kind, parts
from open_any
union all
select
    o.part, o.candidate, o.q, 'top' as kind,
    o.parts & set_bit(coalesce(t.parts, bitstring('0', len($parts)::integer)), list_position($parts, o.part) - 1, 1)
        as parts
from open_any as o
left join tops as t
    on t.range_id = o.range_id and t.group_id = o.group_id
where o.q >= $threshold
