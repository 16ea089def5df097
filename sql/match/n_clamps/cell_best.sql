-- matches (n >= 4 clamps), cell_best: per probe, the best member found so far (the
-- smallest member_order of every round's hits).
-- input tables: cell_best_before, cell_hits
select part, candidate, match_part, min(member_order) as member_order
from (select * from cell_best_before union all select * from cell_hits)
group by all
