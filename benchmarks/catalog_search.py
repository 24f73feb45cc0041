"""The catalog's searches over 10 000 runs on SQLite and on a throw-away PostgreSQL server.

    .venv/bin/python -m benchmarks.catalog_search [--runs 10000] [--repeat 20]

For each search (the API's first page of 100 and the total count, as ``GET /runs`` answers):
the median time on each engine, whether both engines selected the same runs, and the query
plan's use of an index. The ratio PostgreSQL/SQLite is measured in the same run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import statistics
import tempfile
import time
from pathlib import Path

from sqlalchemy import insert, select, text

from bench.catalog import Catalog, RunRow, SubjectRow
from bench.catalog.search import RunFilter
from tests.pg_server import PgServer

SEARCHES = {
    "study": RunFilter(study="study-3"),
    "subject": RunFilter(subject="P0042"),
    "task+test+valid": RunFilter(task="relax", test="bdft", valid=True),
    "lever+since": RunFilter(lever="proto-C", since=dt.date(2027, 9, 1)),
    "study+subject+task": RunFilter(study="study-1", subject="P0002", task="relax"),
    "invalid": RunFilter(valid=False),
}


def fill(cat: Catalog, n_runs: int) -> None:
    t0 = dt.datetime(2026, 1, 1, tzinfo=dt.timezone.utc)
    with cat.engine.begin() as conn:
        conn.execute(insert(SubjectRow), [
            {"id": i + 1, "code": f"P{i + 1:04d}", "sex": "female" if i % 2 else "male",
             "age_years": 30.0, "mass_kg": 70.0, "height_m": 1.75, "notes": "", "created": t0}
            for i in range(200)])
        tasks, tests = ("position", "relax", "force"), ("fdft", "b2fol", "bdft", "cd")
        conn.execute(insert(RunRow), [
            {"id": i + 1, "test": tests[i % 4], "subject_id": 1 + (i * 7) % 200,
             "state": "done", "reason": "", "params": {}, "progress": {}, "summary": {},
             "created": t0 + dt.timedelta(minutes=90 * i), "study": f"study-{i % 5}",
             "session": 1 + i % 2, "task": None if i % 4 == 3 else tasks[(i // 4) % 3],
             "lever_name": ("paper-table-1", "proto-B", "proto-C", "proto-D")[(i // 12) % 4],
             "software": "0.1.0", "valid": i % 20 != 0, "valid_reason": ""}
            for i in range(n_runs)])
        if cat.engine.dialect.name == "postgresql":
            conn.execute(text("ANALYZE"))


def plan(cat: Catalog, where: RunFilter) -> str:
    q = where.apply(select(RunRow)).order_by(RunRow.id).limit(100)
    sql = str(q.compile(cat.engine, compile_kwargs={"literal_binds": True}))
    prefix = "EXPLAIN QUERY PLAN " if cat.engine.dialect.name == "sqlite" else "EXPLAIN "
    with cat.engine.connect() as conn:
        rows = conn.execute(text(prefix + sql)).all()
    lines = [str(r[-1]).strip(" ->") for r in rows]
    return " | ".join(x for x in lines if "ndex" in x) or " | ".join(lines)


def time_search(cat: Catalog, where: RunFilter, repeat: int) -> tuple[float, list[int], int]:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        rows, total = cat.search(where, limit=100)
        times.append(time.perf_counter() - t)
    return statistics.median(times), [r.id for r in rows], total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    pg = PgServer().start()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cats = {"sqlite": Catalog(f"sqlite:///{Path(tmp) / 'c.sqlite'}"),
                    "postgresql": Catalog(pg.new_database())}
            for cat in cats.values():
                fill(cat, args.runs)
            print(f"{args.runs} runs, 200 subjects; first page of 100 and the count, median of "
                  f"{args.repeat}")
            for name, where in SEARCHES.items():
                res = {e: time_search(c, where, args.repeat) for e, c in cats.items()}
                same = res["sqlite"][1:] == res["postgresql"][1:]
                ms = {e: 1000 * r[0] for e, r in res.items()}
                ratio = ms["postgresql"] / ms["sqlite"]
                print(f"{name:20s} {res['sqlite'][2]:5d} runs  sqlite {ms['sqlite']:6.1f} ms  "
                      f"postgresql {ms['postgresql']:6.1f} ms  (×{ratio:.2f})  same rows: {same}")
                for e, c in cats.items():
                    print(f"    {e:10s} plan: {plan(c, where)[:140]}")
    finally:
        pg.stop()


if __name__ == "__main__":
    main()
