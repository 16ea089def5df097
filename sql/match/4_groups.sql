-- matches, step 4, groups: per group of references, the bins it reaches and the union of
-- its members' match boxes (low_k..high_k, widened by 1e-9 so rounding only keeps a member).
-- input table: refs; parameter: $tol
select
    group_id, part,
    any_value(from_0) as from_0, any_value(to_0) as to_0,
    any_value(from_1) as from_1, any_value(to_1) as to_1,
    any_value(from_2) as from_2, any_value(to_2) as to_2,
    count(*) as ref_count,
    min(side_0) * (1 - $tol) * (1 - 1e-9) as low_0, max(side_0) * (1 + $tol) * (1 + 1e-9) as high_0,
    min(side_1) * (1 - $tol) * (1 - 1e-9) as low_1, max(side_1) * (1 + $tol) * (1 + 1e-9) as high_1,
    min(side_2) * (1 - $tol) * (1 - 1e-9) as low_2, max(side_2) * (1 + $tol) * (1 + 1e-9) as high_2
from refs
group by group_id, part
