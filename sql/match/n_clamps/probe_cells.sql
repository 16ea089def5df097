-- matches (n >= 4 clamps), probe_cells: every probe asked and every occupied contact cell
-- of its part that its grasp reaches, with the cell's best member (top_order): each side
-- in a bin its range reaches (from_k..to_k, refs), each of contact 3's three distances in
-- a bin its range reaches (further_k), each of contact 0, 1 and 2's polar angles in a bin
-- within the cone (tilt_k: an axis at polar angle p' lies within the cone of one at p
-- only if |p - p'| <= cone, or p + p' >= 180 - cone, which needs p >= 90 - cone), and the
-- axes' polar ranges (axes_within). A match passes each, so it lies in one of these cells.
-- input tables: asked, refs, contact_cells; parameters: $tol, $u, $w, $cone_deg
with ranges as (
    select
        a.part, a.candidate, a.match_part,
        r.from_0, r.to_0, r.from_1, r.to_1, r.from_2, r.to_2, r.polar_0, r.polar_1, r.polar_2,
        bin_from(r.further_dist[1], $tol, $u) as lo_0, bin_to(r.further_dist[1], $tol, $u) as hi_0,
        bin_from(r.further_dist[2], $tol, $u) as lo_1, bin_to(r.further_dist[2], $tol, $u) as hi_1,
        bin_from(r.further_dist[3], $tol, $u) as lo_2, bin_to(r.further_dist[3], $tol, $u) as hi_2
    from asked as a
    join refs as r
        on r.part = a.part and r.candidate = a.candidate
),
further as (
    select q.*, f0.range as further_0, f1.range as further_1, f2.range as further_2
    from ranges as q, range(q.lo_0, q.hi_0 + 1) as f0, range(q.lo_1, q.hi_1 + 1) as f1,
         range(q.lo_2, q.hi_2 + 1) as f2
)
select f.part, f.candidate, f.match_part, c.cell_id, c.top_order
from further as f
join contact_cells as c
    on c.part = f.match_part and c.further_0 = f.further_0 and c.further_1 = f.further_1
   and c.further_2 = f.further_2
where c.bin_0 between f.from_0 and f.to_0
  and c.bin_1 between f.from_1 and f.to_1
  and c.bin_2 between f.from_2 and f.to_2
  and c.tilt_0 between tilt_from(f.polar_0, $cone_deg, $w) and tilt_to(f.polar_0, $cone_deg, $w)
  and c.tilt_1 between tilt_from(f.polar_1, $cone_deg, $w) and tilt_to(f.polar_1, $cone_deg, $w)
  and c.tilt_2 between tilt_from(f.polar_2, $cone_deg, $w) and tilt_to(f.polar_2, $cone_deg, $w)
  and axes_within(f.polar_0, f.polar_0, f.polar_1, f.polar_1, f.polar_2, f.polar_2,
                  c.polar_lo_0, c.polar_hi_0, c.polar_lo_1, c.polar_hi_1, c.polar_lo_2, c.polar_hi_2, $cone_deg)
