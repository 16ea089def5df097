-- matches, step 2: for every reference grasp (view 0 of a candidate) the cells of the
-- other parts that its hyper-rectangle reaches and where a member may lie inside it:
-- the probes of the first rounds, which rank members in their whole cell (sub = 0).
-- A side s may match sides in [s (1 - $tol), s (1 + $tol)], in log units [lo, hi];
-- the bins it covers are first..last (at most cells_per_range + 2 with the slack),
-- joined to the occupied cells on equal keys. Inside a cell the sub-bins it covers
-- form a mask (one bit per sub-cell, as in match_cells); a cell whose occupancy
-- shares no bit with it holds no member within the range and is never probed.
-- Bounds are widened by 1e-9 of a (sub-)bin, so rounding can only keep a probe.
-- input views: ref, sub_cells; parameters: $tol, $h, $k, $span (cells_per_range + 2)
with spans as (
    select
        part, candidate,
        ln(side_0) + ln(1 - $tol) as lo_0, ln(side_0) + ln(1 + $tol) as hi_0,
        ln(side_1) + ln(1 - $tol) as lo_1, ln(side_1) + ln(1 + $tol) as hi_1,
        ln(side_2) + ln(1 - $tol) as lo_2, ln(side_2) + ln(1 + $tol) as hi_2
    from ref
),
bins as (
    select
        *,
        cast(floor(lo_0 / $h - 1e-9) as bigint) as first_0, cast(floor(hi_0 / $h + 1e-9) as bigint) as last_0,
        cast(floor(lo_1 / $h - 1e-9) as bigint) as first_1, cast(floor(hi_1 / $h + 1e-9) as bigint) as last_1,
        cast(floor(lo_2 / $h - 1e-9) as bigint) as first_2, cast(floor(hi_2 / $h + 1e-9) as bigint) as last_2
    from spans
),
steps as (
    select a.range as d_0, b.range as d_1, c.range as d_2
    from range($span) as a, range($span) as b, range($span) as c
),
covered as (
    select b.*, first_0 + d_0 as bin_0, first_1 + d_1 as bin_1, first_2 + d_2 as bin_2
    from bins as b, steps as s
    where first_0 + d_0 <= last_0 and first_1 + d_1 <= last_1 and first_2 + d_2 <= last_2
),
cells as (
    select distinct part, bin_0, bin_1, bin_2, cell_count, occupancy
    from sub_cells
),
reached as (
    select
        r.part, r.candidate,
        c.part as match_part, c.bin_0, c.bin_1, c.bin_2, c.cell_count, c.occupancy,
        least($k - 1, greatest(0, cast(floor(r.lo_0 / $h * $k - 1e-9) as bigint) - $k * c.bin_0)) as from_0,
        least($k - 1, greatest(0, cast(floor(r.lo_1 / $h * $k - 1e-9) as bigint) - $k * c.bin_1)) as from_1,
        least($k - 1, greatest(0, cast(floor(r.lo_2 / $h * $k - 1e-9) as bigint) - $k * c.bin_2)) as from_2,
        least($k - 1, greatest(0, cast(floor(r.hi_0 / $h * $k + 1e-9) as bigint) - $k * c.bin_0)) as to_0,
        least($k - 1, greatest(0, cast(floor(r.hi_1 / $h * $k + 1e-9) as bigint) - $k * c.bin_1)) as to_1,
        least($k - 1, greatest(0, cast(floor(r.hi_2 / $h * $k + 1e-9) as bigint) - $k * c.bin_2)) as to_2
    from covered as r
    join cells as c
        on c.bin_0 = r.bin_0 and c.bin_1 = r.bin_1 and c.bin_2 = r.bin_2
       and c.part <> r.part
),
masked as (
    -- bits from..to of one side, repeated along the next side by a geometric series:
    -- sum over j in lo..hi of 2^(B j) = (2^(B (hi + 1)) - 2^(B lo)) / (2^B - 1)
    select
        *,
        ((cast(1 as hugeint) << cast(to_2 + 1 as integer)) - (cast(1 as hugeint) << cast(from_2 as integer)))
        * (((cast(1 as hugeint) << cast($k * (to_1 + 1) as integer)) - (cast(1 as hugeint) << cast($k * from_1 as integer)))
           // ((cast(1 as hugeint) << cast($k as integer)) - 1))
        * (((cast(1 as hugeint) << cast($k * $k * (to_0 + 1) as integer)) - (cast(1 as hugeint) << cast($k * $k * from_0 as integer)))
           // ((cast(1 as hugeint) << cast($k * $k as integer)) - 1)) as reach
    from reached
)
select part, candidate, match_part, bin_0, bin_1, bin_2, 0 as sub, cell_count as cell_size
from masked
where occupancy & reach <> 0
