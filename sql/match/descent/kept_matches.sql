-- matches (descent), kept_matches: per grasp and other part, its best match over the levels
-- joined so far (the highest match_q; ties: the smaller candidate id, then view).
-- input table: kept_matches (every level's matches, merged)
select *
from kept_matches
qualify row_number() over (
    partition by part, candidate, match_part order by match_q desc, match_candidate, match_view) = 1
