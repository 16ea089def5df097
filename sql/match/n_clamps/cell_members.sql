-- matches (n >= 4 clamps), cell_members: every member (feature view) with its contact
-- cell, its rank in the cell by member_order (rank 1 is the cell's best member) and the
-- features the exact test reads (so a round joins no other table; further_dist_0..2 as in
-- the lists, 11_lists), ordered by cell_rank (a
-- round reads the row groups of its ranks only).
-- input tables: members, contact_cells; parameters: $u, $w
select
    m.part, c.cell_id, m.member_order,
    m.side_0, m.side_1, m.side_2, m.polar_0, m.azimuth_0, m.polar_1, m.azimuth_1, m.polar_2, m.azimuth_2,
    m.further_dist, m.further_chirality, m.further_polar, m.further_azimuth, m.further_height,
    m.further_dist[1] as further_dist_0, m.further_dist[2] as further_dist_1, m.further_dist[3] as further_dist_2,
    row_number() over (partition by c.cell_id order by m.member_order) as cell_rank
from members as m
join contact_cells as c
    on c.part = m.part and c.bin_0 = m.bin_0 and c.bin_1 = m.bin_1 and c.bin_2 = m.bin_2
   and c.further_0 = bin_of(m.further_dist[1], $u)
   and c.further_1 = bin_of(m.further_dist[2], $u)
   and c.further_2 = bin_of(m.further_dist[3], $u)
   and c.tilt_0 = tilt_of(m.polar_0, $w)
   and c.tilt_1 = tilt_of(m.polar_1, $w)
   and c.tilt_2 = tilt_of(m.polar_2, $w)
order by cell_rank
