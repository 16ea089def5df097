-- matches, step 1: every feature view located in its cell and sub-cell, ranked by
-- quality in both (rank 1 is the member with the highest q). Candidate ids are
-- numbered by descending q within their part (ties by the enumeration order, see
-- pipeline.candidates), so ordering by candidate, view is ordering by q.
-- A cell is one part's side bins (bin_0, bin_1, bin_2). Each bin is split in $k
-- sub-bins; sub-cell (fine_0, fine_1, fine_2) is numbered
-- sub = fine_0 * $k^2 + fine_1 * $k + fine_2.
-- input view: features; parameters: $h (log-width of a bin), $k (sub-bins per side)
with located as (
    select
        *,
        least($k - 1, greatest(0, cast(floor(ln(side_0) / $h * $k) as bigint) - $k * bin_0)) as fine_0,
        least($k - 1, greatest(0, cast(floor(ln(side_1) / $h * $k) as bigint) - $k * bin_1)) as fine_1,
        least($k - 1, greatest(0, cast(floor(ln(side_2) / $h * $k) as bigint) - $k * bin_2)) as fine_2
    from features
)
select
    part, candidate, view, q,
    side_0, side_1, side_2,
    polar_0, azimuth_0, polar_1, azimuth_1, polar_2, azimuth_2,
    bin_0, bin_1, bin_2, fine_0, fine_1, fine_2,
    cast(fine_0 * $k * $k + fine_1 * $k + fine_2 as integer) as sub,
    candidate * 8 + view as member_order,
    row_number() over (partition by part, bin_0, bin_1, bin_2
                       order by candidate, view) as cell_rank,
    row_number() over (partition by part, bin_0, bin_1, bin_2, fine_0, fine_1, fine_2
                       order by candidate, view) as sub_rank
from located
