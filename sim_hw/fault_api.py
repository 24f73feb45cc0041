"""Loopback control endpoint of the standalone simulated rig: JSON over HTTP.

A person or a test changes the physical set-up and injects faults while the rig runs:

- ``GET  /state``  — sample index, set-up, e-stop, shaker module and platform state (with the
  setpoint arrival log: count, largest and 99th-percentile gap in ms), faults
- ``POST /setup``  — ``{"hand_on_grip": bool, "lever_locked": bool, "shaker_attached": bool}``
  (any subset); the SAFETY frame follows
- ``POST /estop``  — ``{"pressed": bool}``
- ``POST /fault``  — a :class:`~sim_hw.rig.FaultRequest`, e.g. ``{"kind": "node_silent",
  "node": "encoder"}`` or ``{"kind": "mavlink_cut", "on": false}``

Bad requests get 400 with ``{"error": "..."}`` naming the problem.
"""

from __future__ import annotations

import json
import math
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from analysis.pilot_model import PilotTask
from sim_hw.platform import arrival_gaps_s

from sim_hw.rig import FaultRequest, SimRig

__all__ = ["ControlServer", "rig_state"]


class SetupRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    hand_on_grip: bool | None = None
    lever_locked: bool | None = None
    shaker_attached: bool | None = None
    task: PilotTask | None = None


class EstopRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    pressed: bool


def _json_stats(stats: dict[str, float | int]) -> dict[str, float | int | None]:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in stats.items()}


def rig_state(rig: SimRig) -> dict[str, Any]:
    """A JSON-ready snapshot of the rig."""
    with rig.lock:
        s = rig.setup
        return {
            "k": rig.k,
            "fs_hz": rig.fs_hz,
            "setup": {"hand_on_grip": s.hand_on_grip, "lever_locked": s.lever_locked,
                      "shaker_attached": s.shaker_attached},
            "estop": rig.estop,
            "shaker": {"state": rig.shaker.state.name.lower(), "k_end": rig.shaker.k_end,
                       "underruns": rig.shaker.underruns,
                       "interlocks": int(rig.shaker.interlocks)},
            "platform": {"state": rig.platform.state.name.lower(),
                         "link_cut": rig.platform.link_cut,
                         "statustexts": rig.platform.statustexts[-10:],
                         "setpoint_arrivals": _json_stats(arrival_gaps_s(
                             np.array(rig.platform.arrivals_k), rig.fs_hz))},
            "faults": {"silent": sorted(rig.faults.silent),
                       "node_errors": dict(rig.faults.node_errors),
                       "garbage_per_s": rig.faults.garbage_per_s},
            "counters": dict(rig.counters),
        }


def _handler(rig: SimRig) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "bdft-sim-rig"

        def log_message(self, fmt: str, *args: Any) -> None:  # keep test output quiet
            pass

        def _reply(self, code: int, body: dict[str, Any]) -> None:
            data = json.dumps(body).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def do_GET(self) -> None:  # noqa: N802 - http.server's naming
            if self.path == "/state":
                self._reply(200, rig_state(rig))
            else:
                self._reply(404, {"error": f"no such resource {self.path}"})

        def do_POST(self) -> None:  # noqa: N802
            length = int(self.headers.get("Content-Length") or 0)
            try:
                body = json.loads(self.rfile.read(length) or b"{}")
            except json.JSONDecodeError as exc:
                self._reply(400, {"error": f"body is not JSON: {exc}"})
                return
            try:
                if self.path == "/setup":
                    rig.set_setup(**SetupRequest.model_validate(body).model_dump())
                elif self.path == "/estop":
                    rig.set_estop(EstopRequest.model_validate(body).pressed)
                elif self.path == "/fault":
                    rig.inject(FaultRequest.model_validate(body))
                else:
                    self._reply(404, {"error": f"no such resource {self.path}"})
                    return
            except ValidationError as exc:
                self._reply(400, {"error": exc.errors(include_url=False, include_context=False)})
                return
            except ValueError as exc:
                self._reply(400, {"error": str(exc)})
                return
            self._reply(200, rig_state(rig))

    return Handler


class ControlServer:
    """The control endpoint in a background thread, on loopback by default."""

    def __init__(self, rig: SimRig, host: str = "127.0.0.1", port: int = 0) -> None:
        self.httpd = ThreadingHTTPServer((host, port), _handler(rig))
        self.httpd.daemon_threads = True
        self.port = int(self.httpd.server_address[1])
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True,
                                        name="sim-rig-control")
        self._thread.start()

    def shutdown(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=2.0)
