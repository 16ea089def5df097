-- matches (n >= 4 clamps), refuted: every grasp being searched and other part that the
-- distance-key cascade refutes: a pair of the start (key_start) with no prefix left at
-- the last depth (key_prefixes) has no member whose sorted key fits the grasp's, so no
-- match in that part; it is not probed (the Python layer adds these rows to ruled_out).
-- input tables: key_start, key_prefixes (the last depth)
select s.part, s.candidate, s.match_part
from key_start as s
anti join key_prefixes as p
    on p.part = s.part and p.candidate = s.candidate and p.match_part = s.match_part
