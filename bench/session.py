"""Where a run happens: the embedded simulated rig (virtual or real time) or an external rig.

The one place in the service that starts a simulated rig; everything downstream gets a
:class:`~drivers.rig.RigConnection`, an operator and, on the simulated rig, the model's exact
FRFs for the report.
"""

from __future__ import annotations

import itertools
import socket
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
from threadpoolctl import threadpool_limits

from analysis.lever import LeverParams
from analysis.pilot_model import PilotTask
from drivers.config import PilotDisplayConfig, RigConfig, load_rig_config
from drivers.rig import RigConnection
from protocols.pilot_display import PilotDisplay
from protocols.operator import AutoConfirmOperator, Operator, SimulatedOperator, TerminalOperator
from sim_hw.model.exact import exact_axis_frf, exact_frfs
from sim_hw.model.params import RealismParams, RigPhysics, Subject
from sim_hw.process import RigProcess
from sim_hw.rig import SimRigConfig
from sim_hw.pacing import EmbeddedSimRig

__all__ = ["REALISM_ON", "Session", "free_loopback_port", "open_session"]

#: ``--realism on``: remnant, per-test variability and lever friction (seeded).
REALISM_ON = RealismParams(remnant_torque_nm=0.02, variability=0.15, coulomb_friction_nm=0.02)
_channels = itertools.count()
#: virtual time: the pilot's display makes its samples every this much rig time, not as each
#: grant's frames are filed (nobody watches it live; a batch shares the work per datagram)
VIRTUAL_DISPLAY_BATCH_S = 0.5


def free_loopback_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port free on 127.0.0.1 right now (UDP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Session:
    rig: RigConnection
    operator: Operator
    subject: Subject
    sim: RigProcess | EmbeddedSimRig | None = None
    physics: RigPhysics | None = None
    display: PilotDisplay | None = None  #: what the pilot sees (:meth:`open_display`)

    def open_display(self, udp: str | None = None, *, page_required: bool | None = None,
                     notify: Callable[[str], None] | None = None) -> PilotDisplay:
        """The pilot's display on this rig: the rig configuration's ``[pilot_display]``, its
        UDP display replaced by ``udp`` if given (``ValueError`` naming a bad address). The
        page counts as the pilot's display where the configuration says so, by default on an
        external rig only."""
        cfg = self.rig.config
        display_cfg = cfg.pilot_display
        if udp is not None:
            display_cfg = PilotDisplayConfig.model_validate(
                {**display_cfg.model_dump(), "udp": udp})
        if page_required is None:
            page_required = (display_cfg.page_required if display_cfg.page_required is not None
                             else self.sim is None)
        if self.display is not None:
            self.display.close()
        self.display = PilotDisplay(self.rig.layer, cfg.calibration, cfg.lever, display_cfg,
                                    cfg.fs_hz, page_required=page_required, notify=notify,
                                    batch_s=VIRTUAL_DISPLAY_BATCH_S
                                    if self.rig.clock.simulated else 0.0)
        return self.display

    def exact(self, freq_hz: np.ndarray, task: PilotTask | None = None
              ) -> dict[str, np.ndarray] | None:
        """The simulated rig's exact FRFs for the pilot holding ``task`` (None on a real
        rig)."""
        if self.physics is None:
            return None
        return exact_frfs(freq_hz, self.physics, self.physics.pilot_for(task))

    def exact_axes(self, test: str, axes: tuple[str, ...], freq_hz: np.ndarray,
                   task: PilotTask | None = None) -> dict[str, np.ndarray] | None:
        """The simulated rig's exact FRF of ``test`` along each of ``axes`` (science.md §9)
        for the pilot holding ``task`` (None on a real rig)."""
        if self.physics is None:
            return None
        pilot = self.physics.pilot_for(task)
        return {a: exact_axis_frf(test, a, freq_hz, self.physics, pilot) for a in axes}

    def close(self) -> None:
        if self.display is not None:
            self.display.close()
        self.rig.close()
        if self.sim is not None:
            self.sim.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_session(*, sim: Literal["fast", "realtime"] | None = "fast",
                 can_url: str | None = None, mavlink_url: str | None = None,
                 config_path: str | None = None, subject: Subject = Subject(),
                 seed: int = 0, realism: bool | RealismParams = False, yes: bool = False,
                 ask=None, transport: Literal["process", "thread"] = "thread",
                 lever: LeverParams | None = None,
                 neuromuscular: dict[str, float] | None = None, imu: bool = True) -> Session:
    """Open the embedded simulated rig (``sim``) or connect to an external one.

    ``realism``: ``True`` for :data:`REALISM_ON`, or the simulated rig's own realism settings.
    ``transport``: the simulated rig in a thread of this process on the in-process bus (the
    default), or in a process of its own over shared-memory rings. ``lever``: the simulated
    rig's lever (a prototype "built"), which its configuration then names as the nameplate.
    ``neuromuscular``: the simulated pilot's factors on the reference parameters (a virtual
    subject in one session, :func:`sim_hw.model.population.session_factors`). ``imu``: the
    simulated rig has a seat IMU (node 8); false gives a rig without one.
    """
    # the service's arrays are small: a pool of BLAS threads would only spin after each call,
    # on the cores the host shares with the simulated rig (≈ 15 % of the host's CPU)
    threadpool_limits(limits=1, user_api="blas")
    cfg = load_rig_config(config_path) if config_path else RigConfig()
    if sim is None:
        cfg = cfg.with_links(can_url, mavlink_url)
        rig = RigConnection.open(cfg, simulated_time=False)
        operator: Operator = AutoConfirmOperator() if yes else TerminalOperator(ask)
        return Session(rig, operator, subject)
    physics = RigPhysics(subject=subject, lever=lever or LeverParams(),
                         neuromuscular=neuromuscular or {},
                         realism=(realism if isinstance(realism, RealismParams)
                                  else REALISM_ON if realism else RealismParams()))
    channel = f"bench-sim-{next(_channels)}"
    port = free_loopback_port()
    mode = "virtual" if sim == "fast" else "realtime"
    config = SimRigConfig(physics=physics, seed=seed, imu=imu)
    embedded: RigProcess | EmbeddedSimRig
    if transport == "process":
        embedded = RigProcess(config, mavlink_port=port, mode=mode, channel=channel)
        can_url = embedded.url
    else:
        embedded = EmbeddedSimRig(config, channel=channel, mavlink_port=port,
                                  interface="bdft_inproc", mode=mode)
        embedded.__enter__()
        can_url = f"inproc://{channel}"
    try:
        cfg = cfg.model_copy(update={"can": can_url, "mavlink": f"udpout:127.0.0.1:{port}",
                                     "lever": physics.lever})
        rig = RigConnection.open(cfg, simulated_time=sim == "fast")
    except BaseException:
        embedded.close()
        raise
    return Session(rig, SimulatedOperator(embedded.rig), subject, embedded, physics)
