-- matches (the cover search), cover_todo: the next grasps to search, at most $batch of those the
-- minimum cover could still need, highest q first: an open grasp whose set (open_sets) is
-- one of table needed's, of the same kind, with its q above the set's bound.
-- input tables: open_sets, needed; parameter: $batch
select distinct o.part, o.candidate, o.q
from open_sets as o
join needed as n
    on n.kind = o.kind and n.parts = o.parts
where o.q > n.above
order by o.q desc, o.part, o.candidate
limit $batch
