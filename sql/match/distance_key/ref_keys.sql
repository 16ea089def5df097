-- matches (n >= 4 clamps), ref_keys: every grasp being searched (todo) with, per
-- distance of its distance key, the first and last key bin its match range
-- [d (1 - tol), d (1 + tol)] reaches (key_from, key_to). If some labelling puts every
-- distance of a member within +-tol of the reference's, the two sorted keys are within
-- +-tol term by term (x -> x (1 +- tol) keeps the order), so a member's key bins lie
-- inside these ranges.
-- input tables: refs, todo; parameters: $tol, $u
with keyed as (
    select r.part, r.candidate, distance_key(r.side_0, r.side_1, r.side_2, r.further_dist) as key
    from refs as r
    semi join todo as o
        on o.part = r.part and o.candidate = r.candidate
)
select
    part, candidate,
    list_transform(key, lambda d: bin_from(d, $tol, $u)) as key_from,
    list_transform(key, lambda d: bin_to(d, $tol, $u)) as key_to
from keyed
