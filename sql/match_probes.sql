-- matches, step 2: for every reference grasp (view 0 of a candidate) the cells of the
-- other parts that its hyper-rectangle reaches and where a member may lie inside it.
-- The range join on the binned sides is written as the bins each range covers
-- (cells_per_range + 1 at most per side), so the join is on equal keys; then the
-- sub-cells the range covers in each cell form a mask (one bit per sub-cell, as in
-- match_members) and a cell whose occupancy shares no bit with it holds no member
-- within the range: that probe is never opened. The sub-cell bounds are widened by
-- 1e-9 of a sub-bin so rounding can only keep a probe, never drop one.
-- input views: features, members; parameters: $tol, $h, $k
with ref as (
    select part, candidate, side_0, side_1, side_2
    from features
    where view = 0
),
ranges as (
    select
        part, candidate,
        unnest(range(cast(floor(ln(side_0 * (1 - $tol)) / $h) as bigint),
                     cast(floor(ln(side_0 * (1 + $tol)) / $h) as bigint) + 1)) as bin_0,
        side_0, side_1, side_2
    from ref
),
ranges_1 as (
    select
        part, candidate, bin_0,
        unnest(range(cast(floor(ln(side_1 * (1 - $tol)) / $h) as bigint),
                     cast(floor(ln(side_1 * (1 + $tol)) / $h) as bigint) + 1)) as bin_1,
        side_0, side_1, side_2
    from ranges
),
ranges_2 as (
    select
        part, candidate, bin_0, bin_1,
        unnest(range(cast(floor(ln(side_2 * (1 - $tol)) / $h) as bigint),
                     cast(floor(ln(side_2 * (1 + $tol)) / $h) as bigint) + 1)) as bin_2,
        side_0, side_1, side_2
    from ranges_1
),
cells as (
    select distinct part, bin_0, bin_1, bin_2, cell_size, occupancy
    from members
),
reached as (
    select
        r.part, r.candidate,
        c.part as match_part, c.bin_0, c.bin_1, c.bin_2, c.cell_size, c.occupancy,
        least($k - 1, greatest(0, cast(floor(ln(r.side_0 * (1 - $tol)) / $h * $k - 1e-9) as bigint) - $k * c.bin_0)) as from_0,
        least($k - 1, greatest(0, cast(floor(ln(r.side_1 * (1 - $tol)) / $h * $k - 1e-9) as bigint) - $k * c.bin_1)) as from_1,
        least($k - 1, greatest(0, cast(floor(ln(r.side_2 * (1 - $tol)) / $h * $k - 1e-9) as bigint) - $k * c.bin_2)) as from_2,
        least($k - 1, greatest(0, cast(floor(ln(r.side_0 * (1 + $tol)) / $h * $k + 1e-9) as bigint) - $k * c.bin_0)) as to_0,
        least($k - 1, greatest(0, cast(floor(ln(r.side_1 * (1 + $tol)) / $h * $k + 1e-9) as bigint) - $k * c.bin_1)) as to_1,
        least($k - 1, greatest(0, cast(floor(ln(r.side_2 * (1 + $tol)) / $h * $k + 1e-9) as bigint) - $k * c.bin_2)) as to_2
    from ranges_2 as r
    join cells as c
        on c.bin_0 = r.bin_0 and c.bin_1 = r.bin_1 and c.bin_2 = r.bin_2
       and c.part <> r.part
),
bounded as (
    -- the sub-bins of each side inside the cell, in order (a range that only grazes
    -- the cell's edge keeps that edge's sub-bin)
    select
        part, candidate, match_part, bin_0, bin_1, bin_2, cell_size, occupancy,
        least(from_0, to_0) as lo_0, greatest(from_0, to_0) as hi_0,
        least(from_1, to_1) as lo_1, greatest(from_1, to_1) as hi_1,
        least(from_2, to_2) as lo_2, greatest(from_2, to_2) as hi_2
    from reached
),
masked as (
    -- bits lo..hi of one side, repeated along the next side by a geometric series:
    -- sum over j in lo..hi of 2^(B j) = (2^(B (hi + 1)) - 2^(B lo)) / (2^B - 1)
    select
        *,
        ((cast(1 as hugeint) << cast(hi_2 + 1 as integer)) - (cast(1 as hugeint) << cast(lo_2 as integer)))
        * (((cast(1 as hugeint) << cast($k * (hi_1 + 1) as integer)) - (cast(1 as hugeint) << cast($k * lo_1 as integer)))
           // ((cast(1 as hugeint) << cast($k as integer)) - 1))
        * (((cast(1 as hugeint) << cast($k * $k * (hi_0 + 1) as integer)) - (cast(1 as hugeint) << cast($k * $k * lo_0 as integer)))
           // ((cast(1 as hugeint) << cast($k * $k as integer)) - 1)) as reach
    from bounded
)
select part, candidate, match_part, bin_0, bin_1, bin_2, cell_size
from masked
where occupancy & reach <> 0
