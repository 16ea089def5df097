-- matches, step 2b: the probes still open after the cell rounds go on in sub-cells.
-- Each opens, inside its cell, every occupied sub-cell its hyper-rectangle reaches
-- (the same sub-bin ranges as match_probes) whose first member can still beat the
-- best match already found for that grasp and part (member_order, see match_open); its ranks
-- restart at 1 inside the sub-cell. Members the cell rounds tried are tried again,
-- which changes nothing: a sub-cell's first match is still its best.
-- input views: probe (open cell probes), ref, sub_cells, found;
-- parameters: $tol, $h, $k
with best as (
    select part, candidate, match_part, min(match_candidate * 8 + match_view) as best_order
    from found
    group by all
),
reached as (
    select
        p.part, p.candidate, p.match_part, p.bin_0, p.bin_1, p.bin_2,
        c.fine_0, c.fine_1, c.fine_2, c.sub, c.sub_count as cell_size, c.top_order,
        cast(floor(ln(r.side_0 * (1 - $tol)) / $h * $k - 1e-9) as bigint) as from_0,
        cast(floor(ln(r.side_1 * (1 - $tol)) / $h * $k - 1e-9) as bigint) as from_1,
        cast(floor(ln(r.side_2 * (1 - $tol)) / $h * $k - 1e-9) as bigint) as from_2,
        cast(floor(ln(r.side_0 * (1 + $tol)) / $h * $k + 1e-9) as bigint) as to_0,
        cast(floor(ln(r.side_1 * (1 + $tol)) / $h * $k + 1e-9) as bigint) as to_1,
        cast(floor(ln(r.side_2 * (1 + $tol)) / $h * $k + 1e-9) as bigint) as to_2
    from probe as p
    join ref as r
        on r.part = p.part and r.candidate = p.candidate
    join sub_cells as c
        on c.part = p.match_part and c.bin_0 = p.bin_0 and c.bin_1 = p.bin_1 and c.bin_2 = p.bin_2
)
select s.part, s.candidate, s.match_part, s.bin_0, s.bin_1, s.bin_2, s.sub, s.cell_size
from reached as s
left join best as b
    on b.part = s.part and b.candidate = s.candidate and b.match_part = s.match_part
-- the sub-cell g = $k * bin + fine must lie in from..to; a member whose sub-bin was
-- clipped into its bin's first (last) sub-cell may sit one below (above) it, and a
-- reached bin always covers those edges, so that side of the test is skipped there
where (s.fine_0 = $k - 1 or $k * s.bin_0 + s.fine_0 >= s.from_0)
  and (s.fine_0 = 0 or $k * s.bin_0 + s.fine_0 <= s.to_0)
  and (s.fine_1 = $k - 1 or $k * s.bin_1 + s.fine_1 >= s.from_1)
  and (s.fine_1 = 0 or $k * s.bin_1 + s.fine_1 <= s.to_1)
  and (s.fine_2 = $k - 1 or $k * s.bin_2 + s.fine_2 >= s.from_2)
  and (s.fine_2 = 0 or $k * s.bin_2 + s.fine_2 <= s.to_2)
  and (b.best_order is null or s.top_order < b.best_order)
