-- matches (descent), member_features: the feature views of the candidates of levels
-- $lo..$hi, with member_rank: their rank by descending q within the part, ties by id (the
-- ids of several levels are not in q order, so step 1 needs the rank).
-- input view: features; parameters: $lo, $hi
select
    *,
    dense_rank() over (partition by part order by q desc, candidate) - 1 as member_rank
from features
where level between $lo and $hi
