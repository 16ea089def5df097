-- matches (the cover search), open_sets: per grasp not yet searched the most it can serve,
-- from the bounds of step 7: kind 'any', its own part and every part it reaches; kind
-- 'top' (only a grasp whose own q is at least $threshold, the best cover's worst-part q),
-- its own part and every part it reaches with a q_max of at least $threshold (a match
-- below it would make it worth less).
-- A part where the grasp is known to have no match (ruled_out) is not reached.
-- input tables: refs, searched, bounds, ruled_out; parameter: $threshold
with open_refs as (
    select r.part, r.candidate, r.q
    from refs as r
    anti join searched as s
        on s.part = r.part and s.candidate = r.candidate
),

reached as (
    select o.part, o.candidate, o.q, o.part as served_part, o.q as q_max
    from open_refs as o
    union all
    select o.part, o.candidate, o.q, b.match_part as served_part, b.q_max
    from open_refs as o
    join bounds as b
        on b.part = o.part and b.candidate = o.candidate
    anti join ruled_out as x
        on x.part = b.part and x.candidate = b.candidate and x.match_part = b.match_part
)

select part, candidate, any_value(q) as q, 'any' as kind, list(served_part order by served_part) as parts
from reached
group by part, candidate
union all
select part, candidate, any_value(q) as q, 'top' as kind, list(served_part order by served_part) as parts
from reached
where q >= $threshold and q_max >= $threshold
group by part, candidate
