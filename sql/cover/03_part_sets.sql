-- cover, step 3, part_sets: per distinct set of parts, the best grasp serving exactly that
-- set (the highest worst-part q; ties: part, candidate) and the set's place in the order the
-- minimum cover reads them (set_order: the largest sets first, then the best worst-part q).
-- input table: cover
with best as (
    select parts, part, candidate, worst_q
    from cover
    qualify row_number() over (partition by parts order by worst_q desc, part, candidate) = 1
)

select *, row_number() over (order by len(parts) desc, worst_q desc, parts) as set_order
from best
