-- cover, step 2, cover: every candidate the cover may choose with the set of parts it
-- serves (its own part plus every part it matches) and its worst-part q.
-- input tables: cover_candidates, matches
with served as (
    select part, candidate, part as served_part, q
    from cover_candidates
    union all
    select part, candidate, match_part as served_part, match_q as q
    from matches
)
select
    part, candidate,
    list(served_part order by served_part) as parts,
    count(*) as n_parts,
    min(q) as worst_q
from served
group by part, candidate
