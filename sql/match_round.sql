-- matches, step 3 (one round): for every open probe, the first member of its cell, in
-- rank order within ranks $lo..$hi, that passes the exact hyper-rectangle test:
-- every side within +-$tol of the reference's, every clamp axis within the friction
-- cone (|cos| of the angle between the two axis lines >= $cos_cone).
-- input views: probe (open probes), members, ref; parameters: $lo, $hi, $tol, $cos_cone
with tried as (
    select
        p.part, p.candidate, p.match_part, p.bin_0, p.bin_1, p.bin_2, p.sub,
        m.rank, m.candidate as match_candidate, m.view as match_view, m.q as match_q
    from probe as p
    join ref as r
        on r.part = p.part and r.candidate = p.candidate
    join members as m
        on m.part = p.match_part
       and m.bin_0 = p.bin_0 and m.bin_1 = p.bin_1 and m.bin_2 = p.bin_2 and m.sub = p.sub
       and m.rank between $lo and $hi
    where abs(m.side_0 - r.side_0) <= $tol * r.side_0
      and abs(m.side_1 - r.side_1) <= $tol * r.side_1
      and abs(m.side_2 - r.side_2) <= $tol * r.side_2
      and abs(sin(radians(r.polar_0)) * sin(radians(m.polar_0)) * cos(radians(r.azimuth_0 - m.azimuth_0))
              + cos(radians(r.polar_0)) * cos(radians(m.polar_0))) >= $cos_cone
      and abs(sin(radians(r.polar_1)) * sin(radians(m.polar_1)) * cos(radians(r.azimuth_1 - m.azimuth_1))
              + cos(radians(r.polar_1)) * cos(radians(m.polar_1))) >= $cos_cone
      and abs(sin(radians(r.polar_2)) * sin(radians(m.polar_2)) * cos(radians(r.azimuth_2 - m.azimuth_2))
              + cos(radians(r.polar_2)) * cos(radians(m.polar_2))) >= $cos_cone
)
select
    part, candidate, match_part, bin_0, bin_1, bin_2, sub,
    arg_min(match_candidate, rank) as match_candidate,
    arg_min(match_view, rank) as match_view,
    arg_min(match_q, rank) as match_q
from tried
group by all
