-- matches, step 4 (after a round): the probes still open. A probe closes when its cell
-- gave a match (the first in rank order is that cell's best), when its cell has no
-- member past rank $hi, or when its next member cannot beat the best match already
-- found for the same reference grasp and part. Members are ordered by
-- member_order = candidate * 8 + view, and candidate ids run in descending q with ties
-- by id, so a smaller member_order is a better match: higher q, or equal q and the
-- smaller id (the tie-break of step 5). Output-sensitive: near-identical neighbours
-- are never tested once a better match is known, ties in q included.
-- input views: probe, hits (this round), found (all rounds), members; parameter: $hi
with best as (
    select part, candidate, match_part, min(match_candidate * 8 + match_view) as best_order
    from found
    group by all
),
open as (
    select p.*
    from probe as p
    anti join hits as h
        on h.part = p.part and h.candidate = p.candidate and h.match_part = p.match_part
       and h.bin_0 = p.bin_0 and h.bin_1 = p.bin_1 and h.bin_2 = p.bin_2 and h.sub = p.sub
    where p.cell_size > $hi
)
select o.*
from open as o
join members as m
    on m.part = o.match_part and m.bin_0 = o.bin_0 and m.bin_1 = o.bin_1 and m.bin_2 = o.bin_2 and m.sub = o.sub
   and m.rank = $hi + 1
left join best as b
    on b.part = o.part and b.candidate = o.candidate and b.match_part = o.match_part
where b.best_order is null or m.member_order < b.best_order
