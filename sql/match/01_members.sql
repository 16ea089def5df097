-- matches, step 1, members: every feature view of every candidate, the rows a reference
-- grasp is matched against, located in its sub-cell (bin_0, bin_1, bin_2: the binned
-- feature columns). member_order = member_rank * 1024 + view (a view is one of at most
-- 6! = 720 relabellings), where member_rank orders a
-- part's candidates by descending q, ties by id (the candidate id itself within one
-- level, pipeline.search.candidates), so a smaller member_order is a better match: higher q,
-- or equal q and the smaller id.
-- plane_x, plane_y: contact 2 in the reference triangle's plane (the position test, 00_macros).
-- input view: member_features (the features searched, with member_rank); parameter: $pos_tol
select
    part, candidate, view, q,
    side_0, side_1, side_2, polar_0, azimuth_0, polar_1, azimuth_1, polar_2, azimuth_2,
    further_dist, further_chirality, further_polar, further_azimuth, further_height,
    list_sum(further_dist) as further_sum,
    plane_x(side_0, side_1, side_2, further_dist, $pos_tol) as plane_x,
    plane_y(side_0, side_1, side_2, further_dist, $pos_tol) as plane_y,
    bin_0, bin_1, bin_2,
    member_rank * 1024 + view as member_order
from member_features
