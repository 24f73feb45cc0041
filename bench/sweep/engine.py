"""Running a sweep's tasks on dask.distributed, and filing their rows.

A ``LocalCluster`` by default (process workers, one thread each, as many as the cores, no
dashboard unless asked), or an existing scheduler by address (``--scheduler`` or
``DASK_SCHEDULER_ADDRESS``): an address that does not answer fails within seconds, naming it —
never a silent local fallback. Each task is submitted under its own key; the client writes a
row as its future completes (``rows/<key>.json``, written whole then renamed), so a worker
that dies after finishing cannot file a row twice, and a worker killed mid-task has its task
re-run by the scheduler. ``results.parquet`` is assembled from the row files; ``--resume`` runs
only the keys without one. A failed task is filed under ``failed/<key>.json`` with its error
and parameters, and the sweep goes on.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis import strict_json
from bench.sweep.design import SweepError, SweepFile, Task
from bench.sweep.task import run_task
from protocols.version import SOFTWARE_VERSION

__all__ = ["disconnect", "SweepOutcome", "assemble", "connect", "rows", "run_serially", "run_sweep"]

CONNECT_TIMEOUT_S = 2.0  # a scheduler answers within milliseconds; retries fill the rest
#: the rows' leading columns; the others follow in name order
_FIRST = ("key", "software", "test", "pilot_seed", "realism", "seed")


@dataclass
class SweepOutcome:
    done: list[str] = field(default_factory=list)  #: keys filed this time
    skipped: list[str] = field(default_factory=list)  #: keys filed before (--resume)
    failed: dict[str, str] = field(default_factory=dict)  #: key → error
    results: Path | None = None
    #: keys filed before by another software version, run again (--resume)
    stale: list[str] = field(default_factory=list)


def connect(scheduler: str | None = None, *, n_workers: int | None = None,
            dashboard: bool = False):
    """A dask client: on the scheduler at ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``), else
    on a new ``LocalCluster``. :class:`SweepError` when the address does not answer."""
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        try:
            return Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot reach the dask scheduler at {address} within "
                             f"{CONNECT_TIMEOUT_S:g} s: {exc}") from None
    cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, host="127.0.0.1",
                           dashboard_address=":0" if dashboard else None)
    return Client(cluster)


def disconnect(client) -> None:
    """Close ``client`` and, when :func:`connect` started one, its ``LocalCluster``."""
    if client is None:
        return
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


def _file(folder: Path, key: str, doc: dict[str, Any]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{key}.json.tmp"
    tmp.write_text(strict_json.dumps(doc))
    tmp.replace(folder / f"{key}.json")


def _filed_by(path: Path) -> str | None:
    """The software version that filed a row (None: unreadable, so it is run again)."""
    try:
        return json.loads(path.read_text()).get("software")
    except (OSError, ValueError, AttributeError):
        return None


def _todo(tasks: list[Task], out: Path, resume: bool
          ) -> tuple[list[Task], list[str], list[str]]:
    """The tasks to run, the keys filed before, and those filed by another software version
    (or unreadable), which are run again: a row's key is its parameters; what filed it is in
    the row."""
    filed = {p.stem: p for p in (out / "rows").glob("*.json")}
    if filed and not resume:
        raise SweepError(f"{out}: holds rows of an earlier sweep: --resume to run only the "
                         "missing keys, or another --out")
    current = {k for k, p in filed.items() if _filed_by(p) == SOFTWARE_VERSION}
    stale = [t.key for t in tasks if t.key in filed and t.key not in current]
    return ([t for t in tasks if t.key not in current], [t.key for t in tasks if t.key in current],
            stale)


def run_sweep(sweep: SweepFile, tasks: list[Task], out: Path, client, *, resume: bool = False,
              on_event: Callable[[str, Task, Any], None] | None = None,
              transport: str = "thread") -> SweepOutcome:
    """Every task not yet filed, on ``client``; rows filed as their futures complete."""
    from distributed import as_completed

    todo, skipped, stale = _todo(tasks, out, resume)
    outcome = SweepOutcome(skipped=skipped, stale=stale)
    (out / "failed").mkdir(parents=True, exist_ok=True)
    by_key = {t.key: t for t in todo}
    futures = [client.submit(run_task, t, transport, key=f"bdft-sweep-{t.key}", pure=False)
               for t in todo]
    for fut in as_completed(futures):
        task = by_key[fut.key.removeprefix("bdft-sweep-")]
        if fut.status == "finished":
            _file(out / "rows", task.key, fut.result())
            (out / "failed" / f"{task.key}.json").unlink(missing_ok=True)
            outcome.done.append(task.key)
            event, detail = "done", None
        else:
            error = repr(fut.exception())
            _file(out / "failed", task.key, {"key": task.key, "error": error, **task.params()})
            outcome.failed[task.key] = error
            event, detail = "failed", error
        fut.release()
        if on_event:
            on_event(event, task, detail)
    outcome.results = assemble(tasks, out, sweep.name)
    return outcome


def run_serially(sweep: SweepFile, tasks: list[Task], out: Path, *, resume: bool = False,
                 on_event: Callable[[str, Task, Any], None] | None = None) -> SweepOutcome:
    """The same, one task after the other in this process (the reference the cluster's rows
    must equal)."""
    todo, skipped, stale = _todo(tasks, out, resume)
    outcome = SweepOutcome(skipped=skipped, stale=stale)
    for task in todo:
        try:
            _file(out / "rows", task.key, run_task(task))
            (out / "failed" / f"{task.key}.json").unlink(missing_ok=True)
            outcome.done.append(task.key)
            if on_event:
                on_event("done", task, None)
        except Exception as exc:  # noqa: BLE001 - a failed task is filed, the sweep goes on
            _file(out / "failed", task.key, {"key": task.key, "error": repr(exc),
                                              **task.params()})
            outcome.failed[task.key] = repr(exc)
            if on_event:
                on_event("failed", task, repr(exc))
    outcome.results = assemble(tasks, out, sweep.name)
    return outcome


def rows(out: Path, keys: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """The filed rows (those of ``keys`` only, if given), sorted by key."""
    wanted = None if keys is None else set(keys)
    found = [json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))
             if wanted is None or p.stem in wanted]
    return sorted(found, key=lambda r: r["key"])


def assemble(tasks: list[Task], out: Path, name: str) -> Path | None:
    """``results.parquet``: one row per filed task of the design."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    found = rows(out, [t.key for t in tasks])
    if not found:
        return None
    columns = sorted({k for r in found for k in r}, key=lambda k: (k not in _FIRST, k))
    table = pa.Table.from_pylist([{k: r.get(k) for k in columns} for r in found])
    path = out / "results.parquet"
    pq.write_table(table.replace_schema_metadata({"sweep": name}), path)
    return path
