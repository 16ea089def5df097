-- matches (n >= 4 clamps), key_reached (one depth of the cascade): every reference grasp,
-- other part and occupied key prefix of that part one distance longer than a prefix of
-- key_prefixes (the previous depth) whose new bin lies in the reference's range
-- key_from..key_to at depth $depth. A pair (grasp, part) with no row left has no member
-- whose sorted key fits the grasp's, so no match in that part.
-- input tables: key_prefixes, ref_keys, key_nodes; parameter: $depth
select p.part, p.candidate, p.match_part, list_append(p.prefix, n.bin) as prefix
from key_prefixes as p
join ref_keys as r
    on r.part = p.part and r.candidate = p.candidate
join key_nodes as n
    on n.part = p.match_part and n.depth = $depth and n.parent = p.prefix
where n.bin between r.key_from[$depth] and r.key_to[$depth]
