-- matches, step 8, worst (bounded mode): per reference grasp that reaches every other part,
-- the bounds of its worst-part q (a grasp's worst-part q is its own q or a match's q,
-- whichever is lower): worst_q_max from q_max, and worst_q_min from the core matches,
-- known only when the core's best member matches in every other part.
-- input table: bounds; parameter: $others (the number of other parts)
select
    part, candidate,
    least(any_value(q), min(q_max)) as worst_q_max,
    case when bool_and(core_match) then least(any_value(q), min(core_q)) end as worst_q_min
from bounds
group by part, candidate
having count(*) = $others
