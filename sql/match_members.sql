-- matches, step 1: every feature view, ranked by quality inside its cell
-- (a cell is one part's bin_0, bin_1, bin_2; rank 1 is the view with the highest q),
-- with the cell's occupancy mask: the cell is split in $k sub-bins per side and bit
-- f_0 * $k^2 + f_1 * $k + f_2 is set when a member lies in sub-cell (f_0, f_1, f_2).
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
    bin_0, bin_1, bin_2,
    row_number() over cell as rank,
    count(*) over cell as cell_size,
    bit_or(cast(1 as hugeint) << cast(fine_0 * $k * $k + fine_1 * $k + fine_2 as integer)) over cell as occupancy
from located
window cell as (partition by part, bin_0, bin_1, bin_2 order by q desc, candidate, view
                rows between unbounded preceding and unbounded following)
