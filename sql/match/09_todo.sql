-- matches, step 9 (bounded mode), todo: the next grasps to search, the contenders: at most
-- $batch of those not yet searched whose worst-part q can still reach $threshold (the best
-- common grasp known), highest upper bound first, less those known to have no match in
-- some part (ruled_out, n >= 4 clamps: they cannot be common).
-- input tables: worst, searched, ruled_out; parameters: $threshold, $batch
select w.part, w.candidate
from worst as w
anti join searched as s
    on s.part = w.part and s.candidate = w.candidate
anti join ruled_out as x
    on x.part = w.part and x.candidate = w.candidate
where w.worst_q_max >= $threshold
order by w.worst_q_max desc, w.part, w.candidate
limit $batch
