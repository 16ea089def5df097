-- matches (n >= 4 clamps, the threshold loop), second_probes: the survivors' probes
-- (probes, made again for them) but the first.
-- input tables: probes, first_probes
select p.*
from probes as p
anti join first_probes as f
    on f.part = p.part and f.candidate = p.candidate and f.match_part = p.match_part
