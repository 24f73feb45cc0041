"""Declarative test definitions (``protocols/definitions/*.toml``) as validated models."""

from __future__ import annotations

import tomllib
from importlib import resources
from collections.abc import Sequence
from pathlib import Path
from typing import Literal, NamedTuple

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from analysis.band import DEFAULT_BAND_HZ
from analysis.miso import MAX_INPUT_COHERENCE
from analysis.multisine import interleave, multisine_lines
from analysis.pilot_model import PilotTask
from analysis.validation import describe_invalid

__all__ = ["ALL_TESTS", "AXIS_INPUT", "Axis", "CAMPAIGN_PROTOCOLS", "COMBINED_TEST", "TASK_INSTRUCTIONS", "TEST_NAMES",
           "Part", "TestDefinition", "builtin_definitions", "load_definition"]

CampaignProtocol = Literal["separate", "combined"]


#: What the operator tells the pilot for each task (Venrooij et al. 2011); a pilot test's steps
#: say it where they hold ``{instruction}``.
TASK_INSTRUCTIONS: dict[PilotTask, str] = {
    PilotTask.POSITION: "keep the lever at the reference position, resist its motion",
    PilotTask.RELAX: "relax the arm and hold the grip loosely, do not correct the lever",
    PilotTask.FORCE: "keep the force on the grip at zero, yield to the lever's motion",
}
_INSTRUCTION = "{instruction}"

#: The platform's axes (rig-icd.md §6.1).
Axis = Literal["surge", "sway", "heave", "roll", "pitch", "yaw"]
#: The channel a motion along each axis is measured by, controlled on and taken as the FRF's
#: input (science.md §9): the seat IMU's specific force along a translation (heave: the seat
#: accelerometer, as ever), the angular acceleration about a rotation.
AXIS_INPUT: dict[str, str] = {"surge": "imu_fx", "sway": "imu_fy", "heave": "seat_accel",
                              "roll": "imu_ax", "pitch": "imu_ay", "yaw": "imu_az"}
#: The channel each kind of excitation controls (the platform: along heave, its default axis).
CONTROLLED_CHANNEL = {"shaker": "stinger_force", "platform": AXIS_INPUT["heave"]}
#: The kinds of excitation that act through the stinger.
NEEDS_STINGER = frozenset({"shaker"})


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Setup(_Model):
    hand_on_grip: bool
    lever_locked: bool
    shaker_attached: bool


class Preconditions(_Model):
    estop_released: bool = True
    lever_locked: bool | None = None
    shaker_attached: bool | None = None
    grip_contact: bool | None = None


class Step(_Model):
    text: str = Field(min_length=3)


class Excitation(_Model):
    kind: Literal["shaker", "platform"]
    axis: Axis = Field("heave", description="the platform's axis it moves along (a shaker "
                       "excitation: heave, unused)")
    also: tuple[Axis, ...] = Field((), description=(
        "the platform's further axes moving in the same run, each on its own interleaved "
        "lines of the set (the first axis has the set's end lines), each with its own "
        "control loop and FRF at this level"))
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ
    level_rms: float = Field(gt=0)
    start_db: float = Field(-12.0, le=0)
    ramp_frames: int = Field(2, ge=0, le=10)
    crest_factor: float = Field(3.5, ge=1.5, le=10, description="random: clipping level")
    signal: Literal["random", "multisine"] = "random"
    match: Literal["rms", "peak"] = Field(
        "rms", description="multisine level: the random test's rms (the pilot feels the same "
                           "stimulus) or its peak, crest_factor × level_rms (higher rms)")
    lines: Literal["all", "random-odd"] = Field(
        "all", description="multisine: every band line, or odd lines with one per group of "
                           "four left out (even and left-out lines measure distortion)")
    peak_refused: str = Field(
        "", description="why this test cannot play a multisine at the random test's peak "
                        "(match = 'peak'); empty where it can")


class Control(_Model):
    channel: Literal["stinger_force", "seat_accel", "imu_fx", "imu_fy", "imu_ax", "imu_ay",
                     "imu_az"]
    frame_s: float = Field(10.0, gt=0)
    relaxation: float = Field(0.7, gt=0, le=1)
    max_step_db: float = Field(6.0, gt=0)
    tolerance_db: float = Field(1.0, gt=0)
    warn_db: float = Field(3.0, gt=0)
    abort_db: float = Field(6.0, gt=0)
    rms_abort_db: float = Field(3.0, gt=0)
    max_converge_frames: int = Field(12, ge=1)
    initial_gain: float = Field(1.0, gt=0)


class Acquisition(_Model):
    averages: int = Field(60, ge=2)
    record_s: float = Field(10.0, gt=0)
    overlap: float = Field(0.0, ge=0, lt=1)
    window: str = "hann"
    precision_db: float | None = Field(
        None, gt=0, le=20, description="stop once every line's 95 % gain bound is within ±dB")
    precision_deg: float | None = Field(
        None, gt=0, le=90, description="… and its 95 % phase bound within ±degrees")
    min_averages: int = Field(
        6, ge=3, description="averages (periods) before precision may stop the acquisition")
    max_input_coherence: float = Field(
        MAX_INPUT_COHERENCE, gt=0, lt=1, description="several axes driven at random: the "
        "median coherence between two inputs past which the run stops, the axes not "
        "separable")
    max_discarded_periods: int = Field(
        3, ge=0, le=20, description="periodic: transient periods the estimate may discard "
        "before the acquisition stops anyway (bounds the run's length and exposure)")


class FrfChannels(_Model):
    input: str
    output: str


class Limits(_Model):
    lever_angle_deg: float = Field(8.0, gt=0)
    stinger_force_n: float | None = Field(None, gt=0)
    seat_accel_m_s2: float | None = Field(None, gt=0)
    drive_v: float | None = Field(None, gt=0)


def _interleave_problem(excitation: Excitation, record_s: float, inputs: int = 2
                        ) -> str | None:
    """Why ``inputs`` interleaved inputs cannot share this excitation's lines (None if they
    can)."""
    n = int(round(record_s * 1000))  # any n works: the lines depend on record_s only
    lines, _ = multisine_lines(n, n / record_s, excitation.band_hz, excitation.lines)
    try:
        interleave(lines, inputs)
    except ValueError as exc:
        what = ("second.design = 'interleaved'" if inputs == 2 and not excitation.also
                else f"{inputs} axes on interleaved lines")
        return (f"{what} on {excitation.band_hz[0]:g}–{excitation.band_hz[1]:g} Hz at "
                f"record_s = {record_s:g} s: {exc}")
    return None


class TestMeta(_Model):
    name: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    title: str
    frf_name: str
    campaigns: tuple[CampaignProtocol, ...] = Field(
        (), description="the campaign protocols that run this test")
    order: int = Field(0, description="its place in those campaigns (smaller first)")


#: how the two actuators of a combined test share the lines: ``interleaved``, each on every
#: second line of the set, both playing all the time (:mod:`analysis.interleaved`);
#: ``alternating``, both on every line in experiments of ``block_periods`` periods, the second
#: negated in every second block (:mod:`analysis.mimo`)
CombinedDesign = Literal["interleaved", "alternating"]


class SecondExcitation(_Model):
    """A second actuator exciting at the same time, with its own control and FRF (the combined
    test), on lines shared with the first as ``design`` says."""

    frf_name: str
    design: CombinedDesign = "interleaved"
    block_periods: int = Field(3, ge=2, le=20, description="alternating: periods per block")
    settle_periods: int = Field(1, ge=1, le=19,
                                description="alternating: discarded after each switch")
    excitation: Excitation
    control: Control
    frf: FrfChannels


class Part(NamedTuple):
    """One actuator's share of a test: its excitation, its control loop, the FRF it measures."""

    excitation: Excitation
    control: Control
    frf: FrfChannels
    frf_name: str


class TestDefinition(_Model):
    """One experimental test: set-up, checks, steps, excitation, control, acquisition."""

    __test__ = False  # not a pytest class

    test: TestMeta
    setup: Setup
    preconditions: Preconditions
    steps: tuple[Step, ...]
    excitation: Excitation
    control: Control
    acquisition: Acquisition
    frf: FrfChannels
    limits: Limits
    second: SecondExcitation | None = None

    @property
    def parts(self) -> tuple[Part, ...]:
        """What each actuator (each of the platform's axes) plays, controls and measures, the
        first first. Several axes: one part per axis, its FRF named ``<frf_name>_<axis>``."""
        exc = self.excitation
        if exc.also:
            return tuple(
                Part(exc.model_copy(update={"axis": axis, "also": ()}),
                     self.control.model_copy(update={"channel": AXIS_INPUT[axis]}),
                     self.frf.model_copy(update={"input": AXIS_INPUT[axis]}),
                     f"{self.test.frf_name}_{axis}")
                for axis in self.axes)
        first = (Part(exc, self.control, self.frf, self.test.frf_name),)
        if self.second is None:
            return first
        s = self.second
        return (*first, Part(s.excitation, s.control, s.frf, s.frf_name))

    @property
    def axes(self) -> tuple[Axis, ...]:
        """The platform's axes the excitation moves (heave alone for a shaker test)."""
        return (self.excitation.axis, *self.excitation.also)

    @property
    def design(self) -> CombinedDesign | None:
        """How the parts share the lines (None: one part): the combined test's design, or
        interleaved for several axes."""
        if self.second is not None:
            return self.second.design
        # several axes: multisines on interleaved lines; random drives, each on the whole
        # band, independent (the multi-input estimator, analysis.miso)
        return ("interleaved" if self.excitation.also and self.excitation.signal == "multisine"
                else None)

    @property
    def needs_task(self) -> bool:
        """A pilot test (the hand on the grip) is run with a task; a hands-off one without."""
        return self.setup.hand_on_grip

    @property
    def tares_grip(self) -> bool:
        """The test uses the grip's load cell (the hand on it, or it measures there): its run
        tares it first, with the hand off."""
        return self.setup.hand_on_grip or "grip" in self.frf.output

    def step_texts(self, task: PilotTask | None) -> tuple[str, ...]:
        """The physical steps as the operator reads them, the task's instruction filled in.
        Raises ``ValueError`` when a pilot test has no task or a hands-off test has one."""
        if self.needs_task and task is None:
            raise ValueError(f"{self.name} is a pilot test: give the task the pilot holds "
                             f"({', '.join(PilotTask)})")
        if not self.needs_task and task is not None:
            raise ValueError(f"{self.name} has no task: the pilot's hands are off the grip")
        text = TASK_INSTRUCTIONS[PilotTask(task)] if task is not None else ""
        return tuple(st.text.replace(_INSTRUCTION, text) for st in self.steps)

    @property
    def checklist_texts(self) -> tuple[str, ...]:
        """The steps for a checklist printed before a task is chosen: where the instruction
        goes, it says to give the run's task (:data:`TASK_INSTRUCTIONS` lists them)."""
        return tuple(st.text.replace(_INSTRUCTION, "the run's task (one of the instructions "
                                     "below)") for st in self.steps)

    @model_validator(mode="after")
    def _consistent(self) -> TestDefinition:
        says = any(_INSTRUCTION in st.text for st in self.steps)
        if self.needs_task and not says:
            raise ValueError("a pilot test (setup.hand_on_grip) must tell the pilot the task: "
                             f"put {_INSTRUCTION} in one of its steps")
        if not self.needs_task and says:
            raise ValueError(f"steps say {_INSTRUCTION} but the pilot's hands are off the grip")
        for exc, ctl, frf, _ in self.parts:
            if exc.kind == "shaker" and exc.axis != "heave":
                raise ValueError("excitation.axis is the platform's: a shaker excitation "
                                 "leaves it out")
            wanted = (CONTROLLED_CHANNEL["shaker"] if exc.kind == "shaker"
                      else AXIS_INPUT[exc.axis])
            if ctl.channel != wanted:
                raise ValueError(f"a {exc.kind} excitation along {exc.axis} controls "
                                 f"{wanted}, not {ctl.channel}")
            if exc.kind == "platform" and frf.input != wanted:
                raise ValueError(f"a platform excitation along {exc.axis} measures its FRF "
                                 f"from {wanted}, not {frf.input}")
        if self.excitation.also:
            exc = self.excitation
            if exc.kind != "platform" or self.second is not None:
                raise ValueError("excitation.also: several axes are the platform's, in a test "
                                 "that moves the seat alone")
            if len(set(self.axes)) != len(self.axes):
                raise ValueError(f"excitation axes {', '.join(self.axes)}: each axis once")
            if exc.signal == "multisine":
                problem = _interleave_problem(exc, self.acquisition.record_s, len(self.axes))
                if problem:
                    raise ValueError(problem)
        if self.second is not None:
            s = self.second
            if s.excitation.kind == self.excitation.kind:
                raise ValueError("second.excitation must use the other actuator")
            if "random" in (self.excitation.signal, s.excitation.signal):
                raise ValueError("a combined test excites with multisines only: set "
                                 "excitation.signal and second.excitation.signal to "
                                 "'multisine'")
            if (s.excitation.band_hz != self.excitation.band_hz
                    or s.excitation.lines != self.excitation.lines):
                raise ValueError("both excitations of a combined test need the same band and "
                                 "lines")
            if s.settle_periods >= s.block_periods:
                raise ValueError("second.settle_periods must be fewer than block_periods")
            if s.design == "interleaved":
                problem = _interleave_problem(self.excitation, self.acquisition.record_s)
                if problem:
                    raise ValueError(problem)
            if s.frf.output != self.frf.output:
                raise ValueError("both FRFs of a combined test share one output")
        for exc, _, _, _ in self.parts:
            if exc.kind in NEEDS_STINGER and not self.setup.shaker_attached:
                raise ValueError(f"a {exc.kind} excitation needs the stinger attached")
        if self.acquisition.precision_deg is not None and self.acquisition.precision_db is None:
            raise ValueError("acquisition.precision_deg needs acquisition.precision_db")
        if self.excitation.signal == "random" and self.excitation.match != "rms":
            raise ValueError("excitation.match = 'peak' applies to a multisine")
        if self.excitation.match == "peak" and self.excitation.peak_refused:
            raise ValueError(f"{self.test.name}: excitation.match = 'peak' cannot run: "
                             f"{self.excitation.peak_refused}; use match = 'rms'")
        if self.excitation.signal == "random" and self.excitation.lines != "all":
            raise ValueError("excitation.lines applies to a multisine: set excitation.signal "
                             "to 'multisine' or lines to 'all'")
        lo = self.excitation.band_hz[0]
        for what, option, length_s in (("acquisition.record_s", "--record-s",
                                        self.acquisition.record_s),
                                       ("control.frame_s", "control.frame_s",
                                        self.control.frame_s)):
            if 1.0 / length_s > lo * (1 + 1e-9):
                raise ValueError(
                    f"{what} = {length_s:g} s gives lines every {1.0 / length_s:g} Hz, coarser "
                    f"than the band's lower edge {lo:g} Hz: set {option} to {1.0 / lo:g} s "
                    "or longer")
        return self

    def problem_at(self, fs_hz: float) -> str | None:
        """Why this definition cannot run at sample rate ``fs_hz`` (None if it can): records
        and control frames must be whole numbers of samples."""
        for what, option, length_s in (("record_s", "--record-s", self.acquisition.record_s),
                                       ("control.frame_s", "control.frame_s",
                                        self.control.frame_s)):
            n = length_s * fs_hz
            if abs(n - round(n)) > 1e-6 * max(n, 1.0):
                step = 1.0 / fs_hz
                near = max(round(n), 1) * step
                return (f"{what} = {length_s:g} s is {n:g} samples at {fs_hz:g} Hz, not a "
                        f"whole number: set {option} to a multiple of {step:g} s (e.g. "
                        f"{near:g} s)")
        return None

    @property
    def name(self) -> str:
        return self.test.name

    def with_acquisition(self, **changes) -> TestDefinition:
        """The same test with other acquisition settings (averages, record_s, overlap).

        The control keeps its own frame length (``control.frame_s``, the resolution the
        plant's sharpest feature needs): the record length is the acquisition's business.
        Raises ``ValueError`` saying which option to change when the combination cannot work.
        """
        acq = {**self.acquisition.model_dump(),
               **{k: v for k, v in changes.items() if v is not None}}
        try:
            return TestDefinition.model_validate({**self.model_dump(), "acquisition": acq})
        except ValidationError as exc:
            raise ValueError("; ".join(e["msg"].removeprefix("Value error, ")
                                       for e in exc.errors(include_url=False))) from None

    @property
    def moves_along(self) -> str | None:
        """The platform's axis a test moving the seat alone moves along (None: the shaker
        takes part)."""
        kinds = {p.excitation.kind for p in self.parts}
        return self.excitation.axis if kinds == {"platform"} else None

    def with_axis(self, axis: str | None) -> TestDefinition:
        """The same test moving the seat along ``axis`` (None keeps it): its excitation,
        controlled channel and FRF input follow (:data:`AXIS_INPUT`). Only a test that
        moves the seat alone (B2FOL, BDFT) has an axis to choose."""
        if axis is None or axis == self.excitation.axis:
            return self
        if self.moves_along is None:
            raise ValueError(f"{self.name}: axis applies to the tests that move the seat "
                             "alone (b2fol, bdft), not to a shaker test")
        channel = AXIS_INPUT.get(axis)
        if channel is None:
            raise ValueError(f"unknown axis {axis!r}: one of {', '.join(AXIS_INPUT)}")
        doc = self.model_dump()
        doc["excitation"]["axis"] = axis
        doc["control"]["channel"] = channel
        doc["frf"]["input"] = channel
        return TestDefinition.model_validate(doc)

    def with_axes(self, axes: Sequence[str] | None) -> TestDefinition:
        """The same test moving the seat along every axis of ``axes`` at once (None keeps
        it): with a multisine (the default), each on its own interleaved lines, the first
        with the set's ends; with random excitation, each with its own independent drive on
        the whole band (:meth:`parts`, :attr:`design`)."""
        if axes is None:
            return self
        axes = tuple(axes)
        if len(axes) < 2:
            return self.with_axis(axes[0] if axes else None)
        one = self.with_axis(axes[0])
        doc = one.model_dump()
        doc["excitation"].update(also=axes[1:])
        try:
            return TestDefinition.model_validate(doc)
        except ValidationError as exc_:
            raise ValueError("; ".join(e["msg"].removeprefix("Value error, ")
                                       for e in exc_.errors(include_url=False))) from None

    def with_level(self, level_rms: float | None) -> TestDefinition:
        return self.with_excitation(level_rms=level_rms)

    def with_excitation(self, **changes) -> TestDefinition:
        """The same test with other excitation settings (level_rms, signal, lines); ``None``
        keeps a setting. Raises ``ValueError`` like :meth:`with_acquisition`."""
        given = {k: v for k, v in changes.items() if v is not None}
        doc = {**self.model_dump(), "excitation": {**self.excitation.model_dump(), **given}}
        if self.second is not None:  # the level is the first's; the signal is shared
            shared = {k: v for k, v in given.items() if k != "level_rms"}
            doc["second"] = {**doc["second"], "excitation": {
                **self.second.excitation.model_dump(), **shared}}
        try:
            return TestDefinition.model_validate(doc)
        except ValidationError as exc_:
            raise ValueError("; ".join(e["msg"].removeprefix("Value error, ")
                                       for e in exc_.errors(include_url=False))) from None


def _read(source: str, text: str) -> TestDefinition:
    try:
        return TestDefinition.model_validate(tomllib.loads(text))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML: {exc}") from exc
    except ValidationError as exc:
        raise ValueError(describe_invalid(exc, source)) from exc


def _builtin_texts() -> dict[str, str]:
    folder = resources.files("protocols").joinpath("definitions")
    return {f.name.removesuffix(".toml"): f.read_text()
            for f in folder.iterdir() if f.name.endswith(".toml")}


def _load_builtins(texts: dict[str, str]) -> dict[str, TestDefinition]:
    """Every built-in test (one file each, named after the test), in campaign order."""
    found = {}
    for stem, text in texts.items():
        d = _read(f"definitions/{stem}.toml", text)
        if d.name != stem:
            raise ValueError(f"definitions/{stem}.toml: test.name is {d.name!r}, not {stem!r}")
        found[stem] = d
    return dict(sorted(found.items(), key=lambda item: (item[1].test.order, item[0])))


_TEXTS = _builtin_texts()
_BUILTINS = _load_builtins(_TEXTS)

#: Every built-in test, in campaign order: the registry the service, the command line and the
#: simulated rig read.
ALL_TESTS: tuple[str, ...] = tuple(_BUILTINS)
#: The tests each campaign protocol runs, in order.
CAMPAIGN_PROTOCOLS: dict[str, tuple[str, ...]] = {
    p: tuple(t for t, d in _BUILTINS.items() if p in d.test.campaigns)
    for p in CampaignProtocol.__args__}
#: The paper's four tests: the separate campaign.
TEST_NAMES = CAMPAIGN_PROTOCOLS["separate"]
#: FDFT and BDFT in one run, both actuators at once (the test with a second excitation).
COMBINED_TEST = next(t for t, d in _BUILTINS.items() if d.second is not None)


def builtin_definitions() -> dict[str, TestDefinition]:
    """The built-in tests by name, in campaign order."""
    return dict(_BUILTINS)


def definition_text(name: str) -> str:
    if name not in ALL_TESTS:
        raise ValueError(f"unknown test {name!r}; one of {', '.join(ALL_TESTS)}")
    return _TEXTS[name]


def load_definition(name_or_path: str | Path) -> TestDefinition:
    """A built-in test by name (:data:`ALL_TESTS`) or a definition file."""
    source = str(name_or_path)
    if source in ALL_TESTS:
        return _BUILTINS[source]
    return _read(source, Path(source).read_text())
