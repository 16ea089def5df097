-- matches split into ranges (pipeline.join.split), on a range's actor, range_hits: the best
-- matches this range's search found, with the member's q (what the driver's bounded-mode
-- loop needs of them: table found and the found members' q).
-- input tables: found, members
select f.part, f.candidate, f.match_part, f.member_order, m.q as match_q
from found as f
join members as m
    on m.part = f.match_part and m.member_order = f.member_order
