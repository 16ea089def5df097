-- matches (n >= 4 clamps), key_nodes: the occupied prefixes of every part's distance keys.
-- A candidate's distance key is its C(n, 2) contact distances sorted, largest first
-- (distance_key: labelling-free, one per candidate), each in a key bin of log-width
-- $u (ln((1 + tol) / (1 - tol)): a match range reaches two or three bins). One row per
-- part, depth d (1 .. C(n, 2)) and occupied prefix: the bins of its first d - 1 distances
-- (parent) and the bin of its d-th (bin).
-- input view: key_members (the canonical view of every candidate a reference may match);
-- parameters: $u, $dims (C(n, 2))
with keys as (
    select distinct
        part,
        list_transform(distance_key(side_0, side_1, side_2, further_dist), lambda d: bin_of(d, $u)) as key_bins
    from key_members
),
depths as (
    select range as depth from range(1, $dims + 1)
)
select distinct k.part, d.depth, k.key_bins[1:d.depth - 1] as parent, k.key_bins[d.depth] as bin
from keys as k, depths as d
