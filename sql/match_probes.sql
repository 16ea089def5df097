-- matches, step 2: for every reference grasp (view 0 of a candidate) the cells of the
-- other parts that its hyper-rectangle reaches: a range join on the binned sides,
-- written as the bins each range covers (cells_per_range + 1 at most per side), so the
-- join is on equal keys.
-- input views: features, members; parameters: $tol, $h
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
        side_1, side_2
    from ref
),
ranges_1 as (
    select
        part, candidate, bin_0,
        unnest(range(cast(floor(ln(side_1 * (1 - $tol)) / $h) as bigint),
                     cast(floor(ln(side_1 * (1 + $tol)) / $h) as bigint) + 1)) as bin_1,
        side_2
    from ranges
),
ranges_2 as (
    select
        part, candidate, bin_0, bin_1,
        unnest(range(cast(floor(ln(side_2 * (1 - $tol)) / $h) as bigint),
                     cast(floor(ln(side_2 * (1 + $tol)) / $h) as bigint) + 1)) as bin_2
    from ranges_1
),
cells as (
    select distinct part, bin_0, bin_1, bin_2, cell_size
    from members
)
select
    r.part, r.candidate,
    c.part as match_part, c.bin_0, c.bin_1, c.bin_2, c.cell_size
from ranges_2 as r
join cells as c
    on c.bin_0 = r.bin_0 and c.bin_1 = r.bin_1 and c.bin_2 = r.bin_2
   and c.part <> r.part
