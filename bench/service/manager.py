"""The run manager: one worker runs one test at a time on the service's rig session.

It turns API requests into runs of the protocol layer, keeps the catalog up to date, fans the
runner's events out to live-status subscribers, and on start-up marks runs that a crash left
``queued`` or ``running`` as ``interrupted``, recovering their recordings.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from mcap.reader import make_reader

from analysis.exposure import Exposure, ExposureMeter
from analysis.frf_io import load_frf
from bench.catalog import Catalog, RunRow, RunRowState, SubjectRow
from bench.service.config import ServiceConfig
from bench.session import Session, open_session
from drivers.config import load_lever
from icd.platform6 import LEG_MAX_M, LEG_MIN_M
from protocols.campaign import (
    PROTOCOLS,
    CampaignResult,
    decompose_runs,
    decomposition_document,
)
from protocols.definition import TestDefinition, load_definition
from protocols.exposure import (DailyExposure, ExposureGuard, lab_day, lab_timezone,
                                moves_seat, recorded_seat_motion)
from protocols.operator import ConfirmedOperator
from protocols.options import OPTION_NAMES, CampaignOptions
from protocols.recording import recover
from protocols.result import RunResult
from protocols.runner import DEFAULT_TASK, TestRunner
from protocols.states import RunState
from protocols.together import first_apart
from protocols.version import SOFTWARE_VERSION
from sim_hw.model.params import Subject

__all__ = ["DROP", "Busy", "EventHub", "LiveRun", "PreconditionFailed",
           "RunManager", "RunsApart", "check_together"]

log = logging.getLogger(__name__)


class Busy(Exception):
    pass


class PreconditionFailed(Exception):
    pass


#: The event that tells a stream to end.
DROP: dict[str, Any] = {"type": "drop"}


class EventHub:
    """Fan-out of events to any number of subscribers. Queues are bounded: a subscriber that
    falls 1000 events behind loses what it had not read and gets :data:`DROP`, which ends its
    stream — it reconnects and starts from a snapshot instead of going on with a gap."""

    def __init__(self) -> None:
        self._subs: list[queue.Queue] = []
        self._lock = threading.Lock()

    def subscribe(self) -> queue.Queue:
        q: queue.Queue = queue.Queue(maxsize=1000)
        with self._lock:
            self._subs.append(q)
        return q

    def unsubscribe(self, q: queue.Queue) -> None:
        with self._lock:
            if q in self._subs:
                self._subs.remove(q)

    def drop_all(self) -> None:
        """End every subscriber's stream (they reconnect and start from a snapshot)."""
        self.publish(DROP)

    def publish(self, event: dict[str, Any]) -> None:
        with self._lock:
            subs = list(self._subs)
        for q in subs:
            try:
                q.put_nowait(event)
            except queue.Full:
                with q.mutex:  # what it had not read is lost anyway: make room for DROP
                    q.queue.clear()
                q.put_nowait(DROP)


#: Live FRF estimates go to subscribers at most this often (≤ 2 per second).
ESTIMATE_PERIOD_S = 0.5


@dataclass
class LiveRun:
    """What the control-room page needs of the run in progress (or the last one)."""

    run_id: int | None = None
    test: str = ""
    estimate: dict[str, Any] | None = None
    estimate_sent_s: float = float("-inf")
    controls: dict[int, dict[str, Any]] = field(default_factory=dict)  # the last, per part


class RunManager:
    def __init__(self, config: ServiceConfig, catalog: Catalog) -> None:
        self.config = config
        self.catalog = catalog
        self.hub = EventHub()
        self.session: Session | None = None
        self._current: dict[str, Any] | None = None
        self.live = LiveRun()
        self._lock = threading.Lock()
        self.recovered: list[int] = []

    # -- life cycle --------------------------------------------------------------------------

    def start(self) -> None:
        self.config.data_dir.mkdir(parents=True, exist_ok=True)
        self._mark_interrupted()
        if self.config.rig_config is not None:
            self.session = open_session(sim=None, config_path=str(self.config.rig_config))
        else:
            lever = load_lever(self.config.sim_lever) if self.config.sim_lever else None
            self.session = open_session(sim=self.config.sim, seed=self.config.seed,
                                        transport=self.config.sim_transport, lever=lever)
        self._file_interrupted_exposures(self.session.rig.config.fs_hz)
        # before the first grant: the display sees the nodes' first frames too
        self.session.open_display(self.config.pilot_display, notify=log.warning)
        if self.config.rig_config is None and self.config.sim == "fast":
            clock = self.session.rig.clock  # virtual time: let the nodes report once
            with self.session.rig.lock:
                clock.advance(clock.seconds(0.3))

    def stop(self) -> None:
        cur = self._current
        if cur is not None:
            cur["abort"].set()
            cur["thread"].join(timeout=10.0)
        if self.session is not None:
            self.session.close()

    def _mark_interrupted(self) -> None:
        for row in self.catalog.runs():
            if row.state not in (RunRowState.QUEUED, RunRowState.RUNNING):
                continue
            recording = row.recording
            if recording and Path(recording).exists() and not _readable(Path(recording)):
                fixed, saved = recover(recording)
                recording = str(fixed)
                reason = f"interrupted: service stopped mid-run; {saved} messages recovered"
            else:
                reason = "interrupted: service stopped mid-run"
            self.catalog.update_run(row.id, state=RunRowState.INTERRUPTED, reason=reason,
                                    recording=recording, finished=_now())
            self.recovered.append(row.id)

    def _file_interrupted_exposures(self, fs_hz: float) -> None:
        """The seat tests the service stopped mid-run: each one's exposure from what its
        recording kept, filed today (the subject may still be in the lab)."""
        for row in map(self.catalog.run, self.recovered):
            if row is None or not row.recording or not Path(row.recording).exists() \
                    or not moves_seat(load_definition(row.test)):
                continue
            try:
                k0, motion = recorded_seat_motion(row.recording)
            except (OSError, ValueError):
                continue  # nothing of the seat was kept
            meter = ExposureMeter(fs_hz, axes=3 if motion.ndim == 2 else 1)
            meter.add(k0, motion)
            subject = self.catalog.subject(row.subject_id)
            if subject is not None:
                self.exposure_guard(subject, row.id).file(f"run-{row.id}", meter.exposure())

    # -- runs --------------------------------------------------------------------------------

    @property
    def busy(self) -> bool:
        cur = self._current
        return cur is not None and cur["thread"].is_alive()

    @staticmethod
    def definition(test: str, params: dict[str, Any]) -> TestDefinition:
        """The test with a run's parameters (its campaign options; ``ValueError`` when they
        cannot go together)."""
        options = CampaignOptions.parse({k: params.get(k) for k in OPTION_NAMES})
        return options.definitions([test])[test]

    def _context(self, definition: TestDefinition, params: dict[str, Any]) -> dict[str, Any]:
        """What the catalog files with a run besides its parameters."""
        cfg = self.session.rig.config
        return {"study": params.get("study"), "session": params.get("session"),
                "task": params.get("task"), "lever_name": cfg.lever.name,
                "lever": cfg.lever.model_dump(mode="json"),
                "calibration": cfg.calibration.model_dump(mode="json"),
                "software": SOFTWARE_VERSION,
                "excitation": {p.frf_name: p.excitation.model_dump(mode="json")
                               for p in definition.parts}}

    def submit(self, test: str, subject_id: int, params: dict[str, Any],
               trail: Callable[[int], list[dict[str, Any]]] | None = None) -> RunRow:
        """Start a run; ``trail(run_id)`` gives who did what to it, for its recording."""
        subject = self.catalog.subject(subject_id)
        if subject is None:
            raise KeyError(f"no subject {subject_id}")
        with self._lock:
            if self.busy or self.session.rig.lock.locked():
                raise Busy("the rig is busy with another run")
            safety = self.session.rig.layer.safety
            if safety is not None and safety.estop:
                raise PreconditionFailed("precondition failed: e-stop released")
            definition = self.definition(test, params)
            problem = definition.problem_at(self.session.rig.config.fs_hz)
            if problem:
                raise ValueError(problem)
            if definition.needs_task:  # the task it runs with, named in the catalog
                params = {**params, "task": params.get("task") or DEFAULT_TASK}
            row = self.catalog.add_run(test, subject_id, params,
                                       **self._context(definition, params))
            run_key = f"run-{row.id}-{test}"
            self.catalog.update_run(row.id, recording=str(self.config.data_dir
                                                          / f"{run_key}.mcap"))
            abort = threading.Event()
            operator = (self.session.operator if self.session.sim is not None
                        else ConfirmedOperator(abort))
            thread = threading.Thread(
                target=self._work, args=(row.id, run_key, definition, subject.to_dict(),
                                         self.exposure_guard(subject, row.id),
                                         operator, abort, trail,
                                         params.get("task"),
                                         {k: params[k] for k in ("study", "session")
                                          if params.get(k) is not None}), daemon=True,
                name=f"run-{row.id}")
            self._current = {"id": row.id, "abort": abort, "thread": thread,
                             "operator": operator}
            self.live = LiveRun(run_id=row.id, test=test)
            thread.start()
        return self.catalog.run(row.id)

    def _work(self, run_id: int, run_key: str, definition, subject: dict,
              exposure: ExposureGuard, operator,
              abort: threading.Event,
              trail: Callable[[int], list[dict[str, Any]]] | None = None,
              task: str | None = None, context: dict[str, Any] | None = None) -> None:
        self.catalog.update_run(run_id, state=RunRowState.RUNNING)
        self.hub.publish({"type": "run", "id": run_id, "state": RunRowState.RUNNING})
        progress: dict[str, Any] = {}

        def on_event(e: dict) -> None:
            kind = e["type"]
            if kind == "estimate":  # live plots only: the latest one, at most 2 per second
                self.live.estimate = {"run_id": run_id, **e}
                self._publish_estimate()
                return
            if kind == "control":
                self.live.controls[e.get("part", 0)] = {"run_id": run_id, **e}
            progress.update({k: v for k, v in e.items()
                             if k not in ("type", "error_db", "freq_hz", "tolerance_db",
                                          "abort_db")})
            if kind in ("state", "progress", "control", "display"):  # the operator sees each
                self.catalog.update_run(run_id, progress=dict(progress))
            self.hub.publish({"run_id": run_id, **e})

        runner = TestRunner(self.session.rig, operator, self.config.data_dir,
                            seed=self.config.seed + run_id, on_event=on_event,
                            abort_event=abort, display=self.session.display,
                            exposure=exposure)
        try:
            result = runner.run(definition, subject, run_key,
                                trail=(lambda: trail(run_id)) if trail else None,
                                task=task, context=context)
        except Exception as exc:  # noqa: BLE001 - the run fails, the service stays up
            self.catalog.update_run(run_id, state=RunRowState.FAILED,
                                    reason=f"internal error: {exc}", finished=_now())
            self.hub.publish({"type": "run", "id": run_id, "state": RunRowState.FAILED})
            return
        summary = {}
        if result.frf is not None:
            frf = result.frf
            summary = {"n_averages": frf.n_averages,
                       "median_coherence": float(np.median(frf.coherence)),
                       "estimator": frf.estimator,
                       "periods_discarded": getattr(frf, "periods_discarded", 0),
                       "stop_reason": result.stop_reason, "crest_factor": result.crest_factor,
                       "distortion_db": getattr(frf, "distortion_level_db", None),
                       "frfs": list(result.frf_paths)}
        if "display_lost_s" in result.context:
            summary["display_lost_s"] = result.context["display_lost_s"]
        if result.exposure is not None:  # filed by the runner's guard, also for a failed run
            e = result.exposure
            summary["exposure"] = {"duration_s": e.duration_s, "wk_rms_m_s2": e.wk_rms_m_s2,
                                   "a8_m_s2": e.a8_m_s2, "vdv_m_s175": e.vdv_m_s175}
        self.catalog.update_run(
            run_id, state=result.state, reason=result.reason, summary=summary,
            recording=str(result.recording) if result.recording else None,
            frf_path=str(result.frf_path) if result.frf_path else None, finished=_now())
        self._publish_estimate(force=True)
        self.hub.publish({"type": "run", "id": run_id, "state": result.state,
                          "reason": result.reason})

    def exposure_guard(self, subject: SubjectRow, run_id: int | None = None
                       ) -> ExposureGuard:
        """The subject's exposure guard on the catalog (the day in the lab's time zone);
        with ``run_id``, the run whose exposure it files."""
        ledger = CatalogLedger(self.catalog, lab_timezone(self.config.timezone), run_id)
        return ExposureGuard(ledger, str(subject.id), self.config.exposure_limits,
                             name=subject.code)

    def exposure_today(self, subject_id: int) -> dict[str, float]:
        """The subject's A(8) and VDV so far today (the lab's day), from the filed exposures."""
        day = CatalogLedger(self.catalog, lab_timezone(self.config.timezone)).today(
            str(subject_id))
        return {"a8_m_s2": day.a8_m_s2, "vdv_m_s175": day.vdv_m_s175, "runs": day.runs}

    def _publish_estimate(self, force: bool = False) -> None:
        """Publish the latest running FRF, at most every ``ESTIMATE_PERIOD_S`` (a slow browser
        never slows acquisition: the runner only stores it)."""
        live = self.live
        now = time.monotonic()
        if live.estimate is None or (not force and now - live.estimate_sent_s
                                     < ESTIMATE_PERIOD_S):
            return
        live.estimate_sent_s = now
        self.hub.publish(live.estimate)

    def abort(self, run_id: int) -> bool:
        cur = self._current
        if cur is None or cur["id"] != run_id or not cur["thread"].is_alive():
            return False
        cur["abort"].set()
        return True

    def estop(self) -> int | None:
        """Abort whatever runs, at once; returns the run aborted (if any)."""
        cur = self._current
        if cur is not None and cur["thread"].is_alive():
            cur["abort"].set()
            return int(cur["id"])
        return None

    def confirm(self, run_id: int) -> bool:
        cur = self._current
        if cur is None or cur["id"] != run_id:
            return False
        op = cur["operator"]
        return op.confirm() if isinstance(op, ConfirmedOperator) else True

    def current_run(self) -> int | None:
        """The id of the run in progress, if any."""
        cur = self._current
        return int(cur["id"]) if cur is not None and cur["thread"].is_alive() else None

    def pending_step(self) -> str | None:
        """The checklist step the current run waits for an operator to confirm (real rig)."""
        cur = self._current
        if cur is None or not cur["thread"].is_alive():
            return None
        op = cur["operator"]
        return op.pending if isinstance(op, ConfirmedOperator) else None

    def decomposition_ready(self, subject_id: int) -> bool:
        done = set(self.latest_runs(subject_id))
        return any(set(tests) <= done for tests in PROTOCOLS.values())

    def exact_decomposition(self, freq_hz: list[float]) -> dict[str, dict] | None:
        """The simulated rig's exact H_ADM and H_BDFT on ``freq_hz`` (None on a real rig)."""
        exact = self.session.exact(np.asarray(freq_hz, dtype=float)) if self.session else None
        if not exact:
            return None
        return {k: {"re": np.real(exact[k]).tolist(), "im": np.imag(exact[k]).tolist()}
                for k in ("h_adm", "h_bdft")}

    def wait(self, timeout_s: float | None = None) -> None:
        cur = self._current
        if cur is not None:
            cur["thread"].join(timeout_s)

    # -- rig and results ---------------------------------------------------------------------

    def rig_status(self) -> dict[str, Any]:
        rig = self.session.rig
        s = rig.layer.safety
        p = rig.platform
        return {
            "transport": {"can": rig.config.can, "mavlink": rig.config.mavlink,
                          "simulated": self.session.sim is not None},
            "k_now": rig.layer.k_now,
            "fs_hz": float(rig.config.fs_hz),
            "nodes": {n: {"state": h.state, "error": h.error}
                      for n, h in rig.layer.nodes().items()},
            "safety": ({"estop": s.estop, "lever_locked": s.lever_locked,
                        "shaker_attached": s.shaker_attached, "grip_contact": s.grip_contact}
                       if s else None),
            "platform": _platform_status(p),
            "shaker": ({"state": st.state, "interlocks": list(st.interlocks)}
                       if (st := rig.shaker.status()) else {"state": None, "interlocks": []}),
            "busy": self.busy,
            "current_run": self._current["id"] if self.busy else None,
        }

    def latest_runs(self, subject_id: int) -> dict[str, RunRow]:
        """The subject's latest done and valid run of each test whose FRF files are there,
        of those a campaign could have run: the seat in heave alone (a run along another
        axis, or several, measures another FRF and is never decomposed with them)."""
        out: dict[str, RunRow] = {}
        for row in self.catalog.runs(subject_id):
            if row.state != RunRowState.DONE or not row.valid:
                continue
            params = row.params or {}
            if params.get("axes") or params.get("axis") not in (None, "heave"):
                continue
            if all(p is not None and p.exists() for p in _frf_files(row).values()):
                out[row.test] = row
        return out

    def decomposition(self, subject_id: int) -> CampaignResult | None:
        """The decomposition of the subject's latest done and valid runs: the four separate
        tests if all are there, else the combined protocol's three; None if neither is
        complete. :class:`RunsApart` when they do not belong together (another task, lever
        or study session)."""
        rows = self.latest_runs(subject_id)
        for protocol, tests in PROTOCOLS.items():
            if set(tests) <= set(rows):
                chosen = [rows[t] for t in tests]
                check_together(chosen)
                runs = {r.test: RunResult(f"run-{r.id}-{r.test}", r.test, RunState.DONE,
                                          frfs={n: load_frf(p) for n, p in
                                                _frf_files(r).items()}) for r in chosen}
                result = CampaignResult(runs=runs, protocol=protocol)
                decompose_runs(result)
                return result
        return None

    def decomposition_document(self, subject_id: int) -> dict | None:
        result = self.decomposition(subject_id)
        return decomposition_document(result) if result else None

    def subject_model(self, subject_id: int) -> Subject | None:
        row = self.catalog.subject(subject_id)
        if row is None:
            return None
        return Subject(sex=row.sex, age_years=row.age_years, mass_kg=row.mass_kg,
                       height_m=row.height_m)


class RunsApart(Exception):
    """Runs asked to be combined that do not belong together; the message names both and
    the field that differs."""


def check_together(rows: list[RunRow]) -> None:
    """Refuse (:class:`RunsApart`) catalog runs that do not belong together
    (:func:`protocols.together.first_apart`): one subject, task, lever and study session."""
    apart = first_apart([(f"run {r.id} ({r.test})", {
        "subject": r.subject_id, "task": r.task if load_definition(r.test).needs_task else None,
        "lever": r.lever if r.lever is not None else {"name": r.lever_name},
        "study": r.study, "session": r.session}) for r in rows])
    if apart is not None:
        raise RunsApart(f"{apart.first} and {apart.other} do not belong together: "
                        f"{apart.why()}")


def _frf_files(row: RunRow) -> dict[str, Path | None]:
    """Each of the run's FRFs and its file."""
    names = (row.summary or {}).get("frfs") or [f"h_{row.test}"]
    return {name: _frf_file(row, name) for name in names}


def _readable(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:  # noqa: BLE001 - any failure to read the summary means "recover it"
        return False


def _now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc)


class CatalogLedger:
    """The catalog as an :class:`~protocols.exposure.ExposureLedger`: subjects by their id
    (as text), the day in the lab's time zone ``tz``; :meth:`file` files the exposure of the
    run ``run_id``."""

    def __init__(self, catalog: Catalog, tz: dt.tzinfo, run_id: int | None = None) -> None:
        self.catalog, self.tz, self.run_id = catalog, tz, run_id

    def _day(self) -> dt.date:
        return lab_day(self.tz)

    def today(self, subject: str) -> DailyExposure:
        rows = self.catalog.exposures(int(subject), self._day())
        return DailyExposure.of((r.a8_m_s2, r.vdv_m_s175) for r in rows)

    def file(self, subject: str, run_id: str, exposure: Exposure) -> None:
        if self.run_id is None:
            raise ValueError(f"exposure of {run_id}: this ledger files no run")
        self.catalog.add_exposure(run_id=self.run_id, subject_id=int(subject), day=self._day(),
                                  duration_s=exposure.duration_s,
                                  wk_rms_m_s2=exposure.wk_rms_m_s2,
                                  a8_m_s2=exposure.a8_m_s2, vdv_m_s175=exposure.vdv_m_s175)


def frf_document(row: RunRow, name: str | None = None) -> dict[str, Any] | None:
    """The run's FRF JSON: its first FRF, or the one called ``name`` (the combined test has
    h_fdft and h_bdft); None when there is none (yet)."""
    path = _frf_file(row, name)
    if path is None or not path.exists():
        return None
    return json.loads(path.read_text())


def _frf_file(row: RunRow, name: str | None = None) -> Path | None:
    """The file of the run's FRF ``name`` (None: its first): a run with several FRFs writes
    ``<run>.<name>.frf.json`` beside the first."""
    if not row.frf_path:
        return None
    first = Path(row.frf_path)
    names = (row.summary or {}).get("frfs") or []
    if name is None or (len(names) <= 1 and name == f"h_{row.test}"):
        return first
    if name not in names:
        return None
    return first.with_name(f"{first.name.split('.')[0]}.{name}.frf.json")


def _platform_status(p) -> dict[str, Any]:
    """The platform's state, pose and legs for the rig status (none where unknown)."""
    known = p.pose_status() if p is not None else {"pose": None, "legs_m": None}
    return {"state": p.state if p else None, **known, "stroke_m": (LEG_MIN_M, LEG_MAX_M)}
