-- matches, step 10, probes: every grasp being searched (todo) and other part it reaches.
-- A part where no member in reach can pass the grasp's axis test gets no probe: it holds
-- no match; so does a part the distance key rules out (ruled_out, n >= 4 clamps).
-- input tables: todo, refs, reach, ruled_out; parameter: $cone_deg
select r.part, r.candidate, r.group_id, t.match_part, t.core_top
from todo as o
join refs as r
    on r.part = o.part and r.candidate = o.candidate
join reach as t
    on t.group_id = r.group_id
anti join ruled_out as x
    on x.part = r.part and x.candidate = r.candidate and x.match_part = t.match_part
where axes_within(r.polar_0, r.polar_0, r.polar_1, r.polar_1, r.polar_2, r.polar_2,
                  t.polar_lo_0, t.polar_hi_0, t.polar_lo_1, t.polar_hi_1, t.polar_lo_2, t.polar_hi_2, $cone_deg)
