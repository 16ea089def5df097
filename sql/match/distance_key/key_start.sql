-- matches (n >= 4 clamps), key_start (depth 0, the cascade's start): every reference
-- grasp and every other part that has candidates, with the empty prefix.
-- input tables: ref_keys, key_nodes
with key_parts as (
    select distinct part
    from key_nodes
)
select r.part, r.candidate, k.part as match_part, cast([] as integer[]) as prefix
from ref_keys as r
join key_parts as k
    on k.part <> r.part
