-- matches (the cover search after a descent), known_grasps: every grasp with rows in
-- kept_matches (the window's grasps searched before the descent, and the descent's own), known
-- exactly: the parts it serves (its own and every part it matches in) and its worst-part q
-- (its own q or its worst match's, whichever is lower), as seen_sets gives a searched grasp.
-- input tables: kept_matches; input view: candidates (every level's)
select
    k.part, k.candidate,
    list_sort(list_distinct(list_append(list(k.match_part), k.part))) as parts,
    least(any_value(c.q), min(k.match_q)) as worst_q
from kept_matches as k
join candidates as c
    on c.part = k.part and c.candidate = k.candidate
group by k.part, k.candidate
