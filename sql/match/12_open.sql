-- matches, step 12, open: the probes asked at this level with the length of their list
-- (a probe whose list is empty has no match at this level and is not opened).
-- input tables: asked, lists
with lengths as (
    select group_id, match_part, count(*) as list_length
    from lists
    group by all
)
select a.part, a.candidate, a.group_id, a.match_part, l.list_length
from asked as a
join lengths as l
    on l.group_id = a.group_id and l.match_part = a.match_part
