-- matches split into ranges (pipeline.join.split), on the driver, ranges: at most $ranges
-- disjoint ranges of from_0 (from_lo..from_hi), holding about equal numbers of references.
-- A range is whole bins, so the grasps of one group (the same bins) are never split.
-- input table: range_refs; parameter: $ranges
with bins as (
    select from_0, count(*) as refs
    from range_refs
    group by from_0
),

running as (
    select
        from_0, refs,
        sum(refs) over (order by from_0) - refs as before,
        sum(refs) over () as total
    from bins
)

select
    cast(floor(before * $ranges / total) as integer) as range_id,
    min(from_0) as from_lo, max(from_0) as from_hi, sum(refs) as refs
from running
group by range_id
