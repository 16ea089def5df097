-- matches, step 1: every feature view, ranked by quality inside its cell
-- (a cell is one part's bin_0, bin_1, bin_2; rank 1 is the view with the highest q).
-- input view: features
select
    part, candidate, view, q,
    side_0, side_1, side_2,
    polar_0, azimuth_0, polar_1, azimuth_1, polar_2, azimuth_2,
    bin_0, bin_1, bin_2,
    row_number() over (partition by part, bin_0, bin_1, bin_2 order by q desc, candidate, view) as rank,
    count(*) over (partition by part, bin_0, bin_1, bin_2) as cell_size
from features
