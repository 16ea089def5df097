-- matches, step 14 (after a round), still_open: the probes that found no match in this round
-- and whose list goes on past rank $hi.
-- input tables: open (this round's open probes), hits; parameter: $hi
select o.*
from open as o
anti join hits as h
    on h.part = o.part and h.candidate = o.candidate and h.match_part = o.match_part
where o.list_length > $hi
