"""Request and response models of the REST API: what ``/openapi.json`` promises, and keeps.

Every error has one layout, :class:`ErrorOut`: ``detail`` says what was wrong, ``errors`` where
(``loc`` as FastAPI gives it, e.g. ``["body", "record_s"]``). Ids are positive integers
below 2⁵³, which every JSON parser holds exactly.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Path
from jsonschema import Draft202012Validator
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    WithJsonSchema,
    model_validator,
)

from analysis.pilot_model import PilotTask
from bench.catalog.schema import STORABLE_TEXT
from bench.catalog.search import IsoDate, RunFilter
from analysis.subject import AgeYears, HeightM, MassKg, Sex
from protocols.definition import ALL_TESTS, Axis, builtin_definitions
from protocols.options import (EXCLUDED, EXCLUDED_AXES, EXCLUDED_FOR_TEST, CampaignOptions, bounds,
                               given)

__all__ = ["MAX_ID", "SSE_EVENT_SCHEMA", "Aborting", "AuditEntry", "ComplexLines", "Confirmed",
           "ConsentIn", "ConsentOut", "Created", "Decomposition", "error_responses", "ErrorItem",
           "ErrorOut", "EstopOut", "ExposureOut", "FrfName", "FrfOut", "GainBounds", "Health",
           "Id", "LeverDeltasIn", "NewLeverIn", "PredictionIn", "PredictionOut", "PrototypeCdIn",
           "RevisionOut", "RigStatus", "RunIn", "RunOut", "RunQuery", "StudyOut", "SubjectIn",
           "SubjectOut", "TodayExposureOut", "ValidityIn"]

MAX_ID = 2**53 - 1  # exact in every JSON parser (a float beyond it is ambiguous)
#: A path id: a positive integer up to 2⁵³ − 1 (anything else is 422, never a database error).
Id = Annotated[int, Path(ge=1, le=MAX_ID)]
TestName = Literal[ALL_TESTS]  # type: ignore[valid-type]
#: FRF names a run can have (``h_<test>``; the combined fdbt: h_fdft and h_bdft).
FrfName = Literal[tuple(dict.fromkeys(  # type: ignore[misc]
    [p.frf_name for d in builtin_definitions().values() for p in d.parts]
    # a test that moves the seat alone, in several axes at once: one FRF per axis
    + [f"{d.test.frf_name}_{axis}" for d in builtin_definitions().values()
       if d.moves_along is not None for axis in Axis.__args__]))]
#: How an FRF was estimated (``analysis.frf_io.load_frf`` reads each).
Estimator = Literal["welch", "periodic", "mimo-periodic", "mimo-interleaved", "mimo-welch"]


def _integral(value: object) -> object:
    """JSON has one number type: 5038.0 is the integer 5038 (strings and booleans are not)."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def json_int(lo: int, hi: int) -> Any:
    """An integer in ``[lo, hi]`` for a strict body model, taking integral JSON numbers like
    5038.0 (its schema stated explicitly: pydantic misplaces the bounds after a validator)."""
    return Annotated[int, BeforeValidator(_integral), Field(ge=lo, le=hi),
                     WithJsonSchema({"type": "integer", "minimum": lo, "maximum": hi})]


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorItem(_Out):
    loc: list[str | int] = Field(description="where: e.g. [\"body\", \"record_s\"]")
    msg: str


class ErrorOut(_Out):
    detail: str = Field(description="what was wrong")
    errors: list[ErrorItem] = Field(default_factory=list, description="where, item by item")


_ERROR_TEXT = {400: "malformed request", 401: "no valid bearer token",
               403: "the token's role may not do this", 404: "no such resource",
               405: "method not allowed (the Allow header lists those that are)",
               409: "conflict with the rig's or the resource's state (busy, or not ready: "
                    "a run without an FRF yet, a subject without all four tests)",
               413: "request body too large", 422: "invalid parameters or body"}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for error statuses, all with :class:`ErrorOut` as JSON."""
    return {c: {"model": ErrorOut, "description": _ERROR_TEXT[c]} for c in codes}


#: One server-sent event as schemathesis and the OpenAPI 3.2 drafts read a stream: ``data``
#: holds one JSON document (a run event, or ``{"type": "rig", …}`` at 2 Hz).
SSE_EVENT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"event": {"type": "string"}, "data": {"type": "string"},
                   "id": {"type": "string"}, "retry": {"type": "integer"}},
    "required": ["data"],
}


class Health(_Out):
    status: Literal["ok"]
    version: str


class SubjectIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")
    sex: Sex
    age_years: AgeYears
    mass_kg: MassKg
    height_m: HeightM
    notes: str = Field("", max_length=2000, pattern=STORABLE_TEXT)


class SubjectOut(_Out):
    id: int
    code: str
    sex: str
    age_years: float
    mass_kg: float
    height_m: float
    notes: str
    created: str


#: Combinations that cannot run: the campaign options' own rules, a test's, and a study's
#: filing (schema, why), published in the schema and checked by the model.
_EXCLUDED: tuple[tuple[dict[str, Any], str], ...] = (
    *EXCLUDED, *(rule for rule in EXCLUDED_FOR_TEST if rule is not EXCLUDED_AXES),
    ({**given(study={"type": "string"}), "not": given(session={"type": "integer"})},
     "a run filed under a study names its session"),
    ({**given(session={"type": "integer"}), "not": given(study={"type": "string"})},
     "session needs study"),
    # last: the generators the contract tests draw requests with canonicalise this schema
    # only with the many alternatives of the axes' rule after the others
    EXCLUDED_AXES,
)


#: averages as a strict JSON integer, within the campaign options' bounds
_Averages = json_int(bounds("averages")["ge"], bounds("averages")["le"])


class RunIn(CampaignOptions):
    """A run to start: the test, the subject, the campaign options (their bounds and rules
    are :class:`~protocols.options.CampaignOptions`'), the task, and where it is filed."""

    model_config = ConfigDict(
        extra="forbid", strict=True, frozen=False,  # strict: no false for 0.0
        json_schema_extra={"allOf": [{"not": schema} for schema, _ in _EXCLUDED]})

    test: TestName
    subject_id: json_int(1, MAX_ID)  # type: ignore[valid-type]
    averages: _Averages | None = Field(  # type: ignore[valid-type]
        None, description=CampaignOptions.model_fields["averages"].description)
    task: PilotTask | None = Field(None, strict=False, description=(
        "what the pilot is told to do in a pilot test: position (resist), relax or force "
        "(yield); relax if left out. A hands-off test (cd) has none"))
    study: str | None = Field(None, min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.-]+$",
                              description="file the run under this study (GET /studies): it "
                              "must follow the study's protocol, tasks and sessions")
    session: json_int(1, 20) | None = Field(  # type: ignore[valid-type]
        None, description="the study's session the run belongs to")

    @model_validator(mode="after")
    def _runnable(self) -> RunIn:
        doc = self.model_dump(mode="json")  # JSON's arrays: what the rules are written for
        for schema, why in _EXCLUDED:
            if Draft202012Validator(schema).is_valid(doc):
                raise ValueError(why)
        return self


class RunParams(_Out):
    averages: int | None = None
    record_s: float | None = None
    overlap: float | None = None
    level: float | None = None
    signal: str | None = None
    lines: str | None = None
    match: str | None = None
    precision_db: float | None = None
    precision_deg: float | None = None
    axis: str | None = None
    axes: list[str] | None = None
    task: str | None = None
    study: str | None = None
    session: int | None = None


class RunProgress(BaseModel):
    """The latest run events merged: state, averages, control frame figures."""

    model_config = ConfigDict(extra="allow")

    state: str | None = None
    detail: str | None = None
    k: int | None = None
    averages: int | None = None
    of: int | None = None
    coherence: float | None = None
    frame: int | None = None
    level_db: float | None = None
    max_error_db: float | None = None
    rms_error_db: float | None = None
    converged: bool | None = None
    display_lost: str | None = Field(None, description="the pilot's display was lost, and "
                                     "how (said once; the run goes on)")


class ExposureOut(_Out):
    duration_s: float
    wk_rms_m_s2: float = Field(description="ISO 2631-1 W_k-weighted rms of the seat's "
                               "vertical acceleration")
    a8_m_s2: float = Field(description="the run's contribution to the daily A(8)")
    vdv_m_s175: float


class RunSummary(_Out):
    n_averages: int | None = None
    median_coherence: float | None = None
    estimator: Estimator | None = None
    periods_discarded: int | None = None
    stop_reason: str | None = None
    crest_factor: float | None = Field(None, description="of the controlled channel")
    distortion_db: float | None = Field(
        None, description="power mean of the output on unexcited lines against the excited "
                          "lines, dB (random-odd multisine only)")
    frfs: list[FrfName] | None = Field(
        None, description="the run's FRFs (GET /runs/{id}/frf?name=…), the first the default")
    exposure: ExposureOut | None = Field(None, description="the seat vibration it exposed "
                                         "its subject to (a test that moves the seat)")
    display_lost_s: float | None = Field(
        None, ge=0, description="rig seconds of the run with the pilot's display lost (its "
        "UDP display refused, or no /pilot page open while a pilot test acquired)")


class AuditEntry(_Out):
    at: str = Field(description="UTC time, ISO 8601")
    token_id: str
    role: str
    label: str
    action: Literal["subject_created", "run_started", "step_confirmed", "run_aborted", "estop",
                    "consent_recorded", "validity_changed", "prediction_made"]
    subject_id: int | None
    run_id: int | None


class RunOut(_Out):
    id: int
    test: str
    subject_id: int
    state: str
    reason: str
    params: RunParams
    progress: RunProgress
    summary: RunSummary
    recording: bool
    created: str
    finished: str | None
    study: str | None = Field(description="the study it is filed under")
    session: int | None
    task: str | None = Field(description="what the pilot was told to do (none: hands off)")
    lever_name: str | None = Field(description="the lever it ran on")
    software: str | None
    valid: bool = Field(description="false once marked invalid (POST /runs/{id}/validity)")
    valid_reason: str
    trail: list[AuditEntry] = Field(description="who started, confirmed and stopped it")


class RunQuery(RunFilter):
    """``GET /runs``: the search's filters (any other parameter is refused) and a page."""

    limit: int = Field(100, ge=1, le=1000, description="runs per page")
    offset: int = Field(0, ge=0, le=MAX_ID, description="runs skipped (oldest first)")

    def where(self) -> RunFilter:
        return RunFilter(**self.model_dump(exclude={"limit", "offset"}))


class ValidityIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    valid: bool
    reason: str = Field(min_length=3, max_length=2000, pattern=STORABLE_TEXT,
                        description="why (kept with the "
                        "revision)")


class RevisionOut(_Out):
    at: str
    token_id: str
    role: str
    valid_before: bool
    reason_before: str
    valid_after: bool
    why: str


class ConsentIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    date: IsoDate = Field(description="the day the subject signed, YYYY-MM-DD")
    protocol_version: str = Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_./+-]+$",
                                  description="the ethics protocol and its version")


class ConsentOut(_Out):
    id: int
    subject_id: int
    date: str
    protocol_version: str
    recorded_by: str = Field(description="the public id of the token that recorded it")
    recorded_at: str


class TodayExposureOut(_Out):
    day: str
    a8_m_s2: float = Field(description="today's A(8) so far (UTC day)")
    vdv_m_s175: float
    runs: int
    limit_a8_m_s2: float = Field(description="no run may take the subject past it")


class StudyOut(_Out):
    name: str
    protocol: dict[str, Any] = Field(description="the campaign options its runs follow")
    tasks: list[str]
    sessions: int
    subjects: list[str] = Field(description="the listed subjects' codes (empty: virtual "
                                "pilots only)")


class Created(_Out):
    id: int


class Confirmed(_Out):
    confirmed: bool


class Aborting(_Out):
    aborting: int


class EstopOut(_Out):
    aborted_run: int | None


class Transport(_Out):
    can: str
    mavlink: str
    simulated: bool


class NodeOut(_Out):
    state: str
    error: str


class SafetyOut(_Out):
    estop: bool
    lever_locked: bool
    shaker_attached: bool
    grip_contact: bool


class PlatformOut(_Out):
    state: str | None
    pose: list[float] | None = Field(None, description=(
        "measured surge, sway, heave (m, heave up) and roll, pitch, yaw (rad), rig-icd.md "
        "§6.1; none until the platform's telemetry has all six"))
    legs_m: list[float] | None = Field(None, description=(
        "the six legs' lengths at that pose, m (their stroke: stroke_m)"))
    stroke_m: tuple[float, float] = Field(description="a leg's shortest and longest, m")


class ShakerOut(_Out):
    state: str | None = Field(description="shaker module: disabled, enabled, fault")
    interlocks: list[str]


class RigStatus(_Out):
    transport: Transport
    k_now: int | None
    fs_hz: float
    nodes: dict[str, NodeOut]
    safety: SafetyOut | None
    platform: PlatformOut
    shaker: ShakerOut
    busy: bool
    current_run: int | None


class GainBounds(BaseModel):
    """The 95 % bounds on ``|hv|``, per line."""

    lo: list[float] = Field(description="lower bound (0 where the circle holds the origin)")
    hi: list[float | None] = Field(description="upper bound; null where it is not finite "
                                   "(fewer than two effective averages, or no coherence)")


class ComplexLines(BaseModel):
    """A complex value per line, as real and imaginary parts."""

    re: list[float | None] = Field(description="null where the value is not finite")
    im: list[float | None] = Field(description="null where the value is not finite")


class FrfOut(BaseModel):
    """An FRF as ``FRF.to_json()`` writes it (README, "FRF results"), plus the run document.
    Strict JSON: a number that is not finite is null, in the fields that say so."""

    model_config = ConfigDict(extra="allow")

    freq_hz: list[float]
    gain_ci95: GainBounds
    h2: ComplexLines | None = Field(None, description="H2; null at a line where it is not "
                                    "finite (no cross-spectrum there)")
    coherence: list[float]
    n_averages: int
    fs_hz: float
    record_s: float
    estimator: Estimator = "welch"
    periods_discarded: int = 0
    stop_reason: str | None = None
    crest_factor: float | None = None
    distortion_db: list[float | None] | None = Field(
        None, description="per unexcited line (distortion_freq_hz), dB; null for random")


class Decomposition(BaseModel):
    """``decomposition.json``: H_ADM, reconstructed and direct H_BDFT, errors per band."""

    model_config = ConfigDict(extra="allow")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class NewLeverIn(_Strict):
    """The new lever by its own terms; a term left out keeps the old lever's value. θ0 and the
    length are not here: a prediction keeps the pilot's posture."""

    kind: Literal["lever"]
    mass_kg: float | None = Field(None, gt=0, le=50)
    x_cg_m: float | None = Field(None, gt=0, le=2)
    j_cg_kgm2: float | None = Field(None, ge=0, le=20)
    spring_k_n_per_m: float | None = Field(None, ge=0, le=1e6)
    spring_r_m: float | None = Field(None, ge=0, le=1)
    damping_nms_per_rad: float | None = Field(None, ge=0, le=1e3)
    k_lever_nm_per_rad: float | None = Field(None, ge=0, le=1e5)


class LeverDeltasIn(_Strict):
    """The change of the lever model's own terms (adding a mass changes all of them)."""

    kind: Literal["deltas"]
    d_inertia_kgm2: float = Field(0.0, ge=-20, le=20, description="ΔJ about the pivot")
    d_damping_nms: float = Field(0.0, ge=-1e3, le=1e3, description="Δc, N m s/rad")
    d_stiffness_nm: float = Field(0.0, ge=-1e5, le=1e5, description="ΔK of the net stiffness")
    d_static_moment_kgm: float = Field(0.0, ge=-20, le=20, description="ΔS, kg m")


class PrototypeCdIn(_Strict):
    """A CD run measured on the prototype: ΔJ, Δc, ΔK fitted against the old lever's CD run."""

    kind: Literal["cd"]
    old_cd_run: json_int(1, MAX_ID)  # type: ignore[valid-type]
    new_cd_run: json_int(1, MAX_ID)  # type: ignore[valid-type]
    d_static_moment_kgm: float = Field(ge=-20, le=20, description="ΔS: a CD test never sees it")


class PredictionIn(_Strict):
    """What a new lever would do to the pilot of two runs: H_BDFT from ``bdft_run`` (a BDFT
    or combined run) and H_FDFT from ``fdft_run`` (an FDFT or combined run)."""

    bdft_run: json_int(1, MAX_ID)  # type: ignore[valid-type]
    fdft_run: json_int(1, MAX_ID)  # type: ignore[valid-type]
    change: Annotated[NewLeverIn | LeverDeltasIn | PrototypeCdIn, Field(discriminator="kind")]
    compare_run: json_int(1, MAX_ID) | None = Field(  # type: ignore[valid-type]
        None, description="a BDFT run on the new lever, to compare with")
    mc_draws: json_int(0, 20000) = 2000  # type: ignore[valid-type]


class PredictionOut(BaseModel):
    """A prediction: ``h_bdft`` and ``h_fdft`` in the FRF JSON layout (estimator
    ``prediction``), κ per line, Monte Carlo intervals, the change and its inputs."""

    model_config = ConfigDict(extra="allow")

    id: int
    created: str
    freq_hz: list[float]
    kappa: list[float]
    flagged_hz: list[float]
    change: dict[str, Any]
    inputs: dict[str, Any]
    comparison: dict[str, Any] | None = None
