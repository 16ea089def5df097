-- matches, step 17, matches: per searched grasp and other part, its best match (the
-- member with the smallest member_order that passes the exact test) with the worst side
-- error and axis angle of that match, and its position error (mm: the largest contact
-- distance after the best rigid alignment of the match's contacts onto the grasp's).
-- input tables: found, refs, members
select
    f.part, f.candidate, f.match_part,
    m.candidate as match_candidate, m.view as match_view, m.q as match_q,
    greatest(abs(m.side_0 - r.side_0) / r.side_0,
             abs(m.side_1 - r.side_1) / r.side_1,
             abs(m.side_2 - r.side_2) / r.side_2,
             further_error(r.further_dist, m.further_dist)) as distance_error,
    degrees(acos(least(1.0,
        axis_cos(r.polar_0, r.azimuth_0, m.polar_0, m.azimuth_0),
        axis_cos(r.polar_1, r.azimuth_1, m.polar_1, m.azimuth_1),
        axis_cos(r.polar_2, r.azimuth_2, m.polar_2, m.azimuth_2),
        further_cos(r.further_polar, r.further_azimuth, m.further_polar, m.further_azimuth)))) as axis_angle_deg,
    position_error(r.side_0, r.side_1, r.side_2, r.further_dist, r.further_height,
                   m.side_0, m.side_1, m.side_2, m.further_dist, m.further_height) as position_error_mm
from found as f
join refs as r
    on r.part = f.part and r.candidate = f.candidate
join members as m
    on m.part = f.match_part and m.member_order = f.member_order
order by f.part, f.candidate, f.match_part
