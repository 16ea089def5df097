-- matches (n >= 4 clamps), contact_cells: every occupied contact cell of every part, the
-- cell of a member being the side bins of its reference triangle (bin_0, bin_1, bin_2)
-- and the bins (log-width $u, one tolerance range) of contact 3's distances to contacts
-- 0, 1, 2 (further_dist[1..3]: further_0, further_1, further_2) and the bins (width $w
-- degrees) of contact 0, 1 and 2's polar angles (tilt_0, tilt_1, tilt_2); with its id,
-- member count, best member (top_order) and the range of each clamp axis's polar angle.
-- input table: members; parameters: $u, $w
with placed as (
    select
        part, member_order, bin_0, bin_1, bin_2, polar_0, polar_1, polar_2,
        bin_of(further_dist[1], $u) as further_0,
        bin_of(further_dist[2], $u) as further_1,
        bin_of(further_dist[3], $u) as further_2,
        tilt_of(polar_0, $w) as tilt_0,
        tilt_of(polar_1, $w) as tilt_1,
        tilt_of(polar_2, $w) as tilt_2
    from members
)
select
    part, bin_0, bin_1, bin_2, further_0, further_1, further_2, tilt_0, tilt_1, tilt_2,
    dense_rank() over (order by part, bin_0, bin_1, bin_2, further_0, further_1, further_2,
                                tilt_0, tilt_1, tilt_2) as cell_id,
    count(*) as member_count, min(member_order) as top_order,
    min(polar_0) as polar_lo_0, max(polar_0) as polar_hi_0,
    min(polar_1) as polar_lo_1, max(polar_1) as polar_hi_1,
    min(polar_2) as polar_lo_2, max(polar_2) as polar_hi_2
from placed
group by part, bin_0, bin_1, bin_2, further_0, further_1, further_2, tilt_0, tilt_1, tilt_2
