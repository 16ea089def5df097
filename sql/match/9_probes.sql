-- matches, step 9, probes: every grasp being searched and other part it reaches, with
-- the length of its group's list (0 when the list is empty), the probes of the rounds.
-- input tables: todo, refs, reach, lists
with lengths as (
    select group_id, match_part, count(*) as list_length
    from lists
    group by all
)
select r.part, r.candidate, r.group_id, t.match_part, t.core_top, coalesce(l.list_length, 0) as list_length
from todo as o
join refs as r
    on r.part = o.part and r.candidate = o.candidate
join reach as t
    on t.group_id = r.group_id
left join lengths as l
    on l.group_id = t.group_id and l.match_part = t.match_part
