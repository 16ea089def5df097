"""The join split into ranges for a Ray cluster (``--ray``): the references are cut into
disjoint ranges of their first side bin, one Ray actor each (:class:`JoinRange`), each a
DuckDB over the run's Parquet files; the driver (:class:`RangeSearches`) keeps the
bounded mode's threshold loop, hands each range its share of every batch of grasps and
unions the ranges' matches into table ``matches``.

A range is whole bins, so the grasps of one group (one part, the same bins) are never
split, and each grasp's best matches do not depend on the split (tested for 3 and 8
ranges against the whole join). Every actor call is a function of its prepared tables and
its arguments, so an actor restarted after its process died answers a retried call
exactly as before.

``cluster`` is a :class:`pipeline.cluster.Cluster` (its ``ray``, ``get``, ``cpus``,
``work`` folder, ``quiet`` and ``retries``); this module imports no Ray itself.
"""
import math
import time
from pathlib import Path

from ..core import sql, store
from ..core.progress import StderrLog
from . import matches


class JoinRange:
    """A Ray actor: one range of the split join, its steps 1-6 in its own DuckDB
    (:func:`pipeline.join.matches.prepare_range`). Every call is a function of those tables and
    its arguments, so an actor restarted after its process died (the tables prepared
    again) answers a retried call exactly as before."""

    def __init__(self, feature_files, cfg, ref_bins, spill_dir, quiet):
        self.log = StderrLog(quiet, f"range {ref_bins[0]}..{ref_bins[1]}: ")
        self.con = sql.connect(threads=1, memory_gib=cfg["matches"]["memory_gib"], spill_dir=spill_dir)
        self.p = matches.prepare_range(self.con, feature_files, cfg, ref_bins, self.log)

    def bounds(self, parts, q_lo):
        """Steps 7-8 of this range's references of q at least ``q_lo``: their rows of table ``worst``."""
        matches.Searches(self.con, self.p, self.log, parts).bounds(q_lo)
        return self.con.table("worst").to_arrow_table()

    def reach_sets(self, parts, range_id):
        """This range's rows of tables ``reach_sets`` and ``group_tops`` (the cover search's,
        :func:`pipeline.join.matches.sets_of`), its groups keyed by ``range_id``."""
        matches.sets_of(self.con, self.p, parts, range_id)
        # a bitstring crosses Arrow as text (as BIT it would arrive as a BLOB)
        sets = self.con.sql("select * replace (parts::varchar as parts) from reach_sets").to_arrow_table()
        return sets, self.con.table("group_tops").to_arrow_table()

    def search(self, todo, parts, what, refute=False):
        """Search the grasps ``todo`` (part, candidate) of this range
        (:func:`pipeline.join.matches.search`): their best matches (part, candidate,
        match_part, member_order, match_q), the search's statistics, the grasps searched
        (all of ``todo`` but, with ``refute``, those refuted) and the pairs found to have no
        match (``ruled_out`` rows of these grasps)."""
        matches.reset_found(self.con)
        self.con.register("todo_rows", todo)
        self.con.execute("create or replace temp table todo as select part, candidate from todo_rows").fetchall()
        self.con.execute("create or replace temp table range_todo as select * from todo").fetchall()
        self.con.unregister("todo_rows")
        stats = matches.Searches(self.con, self.p, self.log, parts).search(what, refute)
        sql.materialise(self.con, "match/split/range_hits")
        ruled = self.con.sql("select x.* from ruled_out as x semi join range_todo as t "
                             "on t.part = x.part and t.candidate = x.candidate").to_arrow_table()
        return (self.con.table("range_hits").to_arrow_table(), stats,
                self.con.table("todo").to_arrow_table(), ruled)

    def write(self, found, path):
        """Step 17 for this range's ``found`` rows, written to ``path`` (atomically)."""
        self.con.register("found_rows", found)
        self.con.execute("create or replace temp table found as "
                         "select part, candidate, match_part, member_order from found_rows").fetchall()
        self.con.unregister("found_rows")
        sql.materialise(self.con, "match/17_matches")
        store.write_table(self.con.table("matches").arrow(), path)
        return path


class RangeSearches:
    """The driver's side of the split join, with the methods of
    :class:`pipeline.join.matches.Searches`: tables ``range_refs`` (every reference, its q and
    its range's bin), ``refs`` (a view of it), ``worst``, ``reach_sets`` and ``group_tops`` (for the cover search),
    ``todo``, ``found``, ``ruled_out``, ``members``
    (the q of every member found) and ``searched`` are in the driver's ``con``, so the
    bounded mode's loop (:func:`pipeline.join.matches.bounded`) runs there unchanged."""

    def __init__(self, cluster, con, feature_files, cfg, p, log):
        t = time.perf_counter()
        self.cluster, self.con, self.log = cluster, con, log
        sql.script(con, "match/00_macros")
        n_refs = sql.materialise(con, "match/split/range_refs", {"tol": p["tol"], "u": p["u"]})
        con.execute("create or replace temp view refs as select * from range_refs").fetchall()
        self.parts = con.execute("select count(distinct part) from range_refs").fetchall()[0][0]
        sql.materialise(con, "match/split/ranges", {"ranges": cluster.cpus})
        rows = con.execute("select range_id, from_lo, from_hi, refs from ranges order by range_id").fetchall()
        self.ranges = [(lo, hi) for _, lo, hi, _ in rows]
        actor = cluster.ray.remote(num_cpus=1, max_restarts=cluster.retries, max_task_retries=cluster.retries,
                                   scheduling_strategy="SPREAD")(JoinRange)
        self.actors = [actor.remote(feature_files, cfg, (lo, hi),
                                      str(cluster.work / f"range-{k}"), cluster.quiet)
                       for k, (lo, hi) in enumerate(self.ranges)]
        matches.reset_found(con)
        con.execute("create or replace temp table searched (part varchar, candidate bigint)").fetchall()
        con.execute("create or replace temp table ruled_out "
                    "(part varchar, candidate bigint, match_part varchar)").fetchall()
        con.execute("create or replace temp table members "
                    "(part varchar, member_order bigint, q double)").fetchall()
        log(f"matches: {n_refs:,} grasps in {len(self.ranges)} ranges of their first side bin "
            f"(sizes {', '.join(str(r[3]) for r in rows)}) on {len(self.actors)} Ray actors "
            f"({time.perf_counter() - t:.1f} s)")

    def bounds(self, q_lo=-math.inf, every_grasp=True):
        """Steps 7-8 on every range (each range makes every grasp's rows: ``every_grasp``
        is the local join's saving only)."""
        tables = self.cluster.get([a.bounds.remote(self.parts, q_lo) for a in self.actors], "matches: bounds")
        self._table("worst", tables)
        return self.con.execute("select count(*) from worst").fetchall()[0][0]

    def q_at(self, k):
        """The ``k``-th highest q of the reference grasps, every range's (the canonical
        views of view ``features``), or None when there are fewer."""
        rows = self.con.execute("select q from features where view = 0 order by q desc limit 1 offset $1",
                                [k - 1]).fetchall()
        return rows[0][0] if rows else None

    def reach_sets(self, parts):
        """Tables ``reach_sets`` and ``group_tops`` of every range, for the cover search (a
        group is one range's: its key holds the range)."""
        tables = self.cluster.get([a.reach_sets.remote(list(parts), k) for k, a in enumerate(self.actors)],
                                  "matches: reach sets")
        self._table("reach_sets", [t[0] for t in tables])
        self.con.execute("create or replace temp table reach_sets as "
                         "select * replace (parts::bit as parts) from reach_sets").fetchall()
        self._table("group_tops", [t[1] for t in tables])

    def _table(self, name, tables):
        import pyarrow as pa

        self.con.register("range_rows", pa.concat_tables(tables))
        self.con.execute(f'create or replace temp table "{name}" as select * from range_rows').fetchall()
        self.con.unregister("range_rows")

    def _share(self, name, k):
        """Range ``k``'s share of table ``todo`` or ``found`` (``sql/match/split/range_<name>.sql``)."""
        lo, hi = self.ranges[k]
        sql.materialise(self.con, f"match/split/range_{name}", {"lo": lo, "hi": hi})
        return self.con.table(f"range_{name}").to_arrow_table()

    def search(self, what, refute=False):
        t = time.perf_counter()
        con = self.con
        calls = []
        for k, a in enumerate(self.actors):
            todo = self._share("todo", k)
            if todo.num_rows:
                calls.append(a.search.remote(todo, self.parts, what, refute))
        results = self.cluster.get(calls, f"matches: {what}")
        n = 0
        for found, _, searched, ruled in results:
            con.register("found_rows", found)
            con.execute("insert into found select part, candidate, match_part, member_order from found_rows").fetchall()
            con.execute("insert into members select distinct f.match_part, f.member_order, f.match_q "
                        "from found_rows as f anti join members as m "
                        "on m.part = f.match_part and m.member_order = f.member_order").fetchall()
            con.unregister("found_rows")
            for table, rows in (("searched", searched), ("ruled_out", ruled)):
                con.register("range_rows", rows)
                con.execute(f"insert into {table} select * from range_rows").fetchall()
                con.unregister("range_rows")
            n += searched.num_rows
        self.log(f"matches: {what}: {n:,} grasps over {len(calls)} ranges ({time.perf_counter() - t:.1f} s)")
        return {"grasps": n, "ranges": [s for _, s, _, _ in results], "seconds": time.perf_counter() - t}

    def matches(self):
        paths = [str(self.cluster.work / f"matches-{k}.parquet") for k in range(len(self.actors))]
        calls = [a.write.remote(self._share("found", k), paths[k]) for k, a in enumerate(self.actors)]
        self.cluster.get(calls, "matches: writing the ranges")
        sql.view_parquet(self.con, "range_matches", paths)
        self.con.execute("create or replace temp table matches as select * from range_matches "
                         "order by part, candidate, match_part").fetchall()
        self.con.execute("drop view range_matches").fetchall()
        for a in self.actors:
            self.cluster.ray.kill(a)
        self.actors = []
        for p in paths:           # in matches.parquet now; free the disk before the run goes on
            Path(p).unlink(missing_ok=True)
