-- cover (a physics rank, pipeline.design.rank), rank_candidates: the grasps whose physics a
-- rank other than q computes, in the order it evaluates them (rank_order: by worst-part q,
-- ties: part, candidate). With a grasp common to all $parts parts ($common): the top
-- $per_set of the common ones; otherwise the top $per_set of every part set.
-- input table: cover; parameters: $common, $parts, $per_set
select part, candidate, parts, worst_q,
       row_number() over (order by worst_q desc, part, candidate) as rank_order
from cover
where not $common or n_parts = $parts
qualify row_number() over (partition by case when $common then null else parts end
                           order by worst_q desc, part, candidate) <= $per_set
