-- matches (n >= 4 clamps), cell_still_open (after a round to rank $hi; with $first after
-- the first test of each probe's best cell, and every rank still to test): the probe cells
-- whose next member (rank $hi + 1) exists and is better than the probe's best found so
-- far (or none is found yet): only there can a better match be. A cell's members run in
-- member_order, so a cell whose next member is worse than the best holds no better match.
-- input tables: cell_open, cell_members, cell_best; parameters: $hi, $first
select o.*
from cell_open as o
join cell_members as c
    on c.cell_id = o.cell_id and c.cell_rank = case when $first then 1 else $hi + 1 end
left join cell_best as b
    on b.part = o.part and b.candidate = o.candidate and b.match_part = o.match_part
where b.member_order is null or c.member_order < b.member_order
