-- matches, step 5: per reference grasp and other part, its best match (highest q, then
-- lowest candidate id) with the worst side error and axis angle of that match.
-- input views: found, ref, features
with chosen as (
    select part, candidate, match_part, match_candidate, match_view, match_q
    from found
    qualify row_number() over (
        partition by part, candidate, match_part
        order by match_q desc, match_candidate, match_view) = 1
)
select
    c.part, c.candidate, c.match_part, c.match_candidate, c.match_view, c.match_q,
    greatest(abs(m.side_0 - r.side_0) / r.side_0,
             abs(m.side_1 - r.side_1) / r.side_1,
             abs(m.side_2 - r.side_2) / r.side_2) as distance_error,
    degrees(acos(least(1.0,
        abs(sin(radians(r.polar_0)) * sin(radians(m.polar_0)) * cos(radians(r.azimuth_0 - m.azimuth_0))
            + cos(radians(r.polar_0)) * cos(radians(m.polar_0))),
        abs(sin(radians(r.polar_1)) * sin(radians(m.polar_1)) * cos(radians(r.azimuth_1 - m.azimuth_1))
            + cos(radians(r.polar_1)) * cos(radians(m.polar_1))),
        abs(sin(radians(r.polar_2)) * sin(radians(m.polar_2)) * cos(radians(r.azimuth_2 - m.azimuth_2))
            + cos(radians(r.polar_2)) * cos(radians(m.polar_2)))))) as axis_angle_deg
from chosen as c
join ref as r
    on r.part = c.part and r.candidate = c.candidate
join features as m
    on m.part = c.match_part and m.candidate = c.match_candidate and m.view = c.match_view
order by c.part, c.candidate, c.match_part
