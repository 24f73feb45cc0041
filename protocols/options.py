"""The campaign options: what a command line, an API request, a sweep or a study may set on a
test's definition — their names, units, bounds and defaults, and the rules of which go
together, once. ``bench run``/``bench campaign``, ``POST /runs``, sweep grids and study
protocols all take :class:`CampaignOptions` and build their definitions with
:meth:`CampaignOptions.definitions`.

The rules are JSON Schema (a combination each schema matches cannot run, and why), so that the
API can publish them in its schema as well as check them:

- :data:`EXCLUDED`: options that cannot go together whatever the test;
- :data:`EXCLUDED_FOR_TEST`: options a given test cannot run (``test`` names it).

What a campaign protocol changes: the combined protocol measures with multisines, so its tests
play multisines unless told otherwise (``signal = "random"`` is refused); a test that cannot
play at the random test's peak (``peak_refused``: CD) plays a campaign's ``match = "peak"`` at
equal rms, and a note says so.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from functools import lru_cache
from typing import Annotated, Any, Literal

from jsonschema import Draft202012Validator
from pydantic import (AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field,
                      SerializerFunctionWrapHandler, TypeAdapter, ValidationError,
                      model_serializer, model_validator)

from analysis.multisine import INTERLEAVED_MIN_LINES, multisine_lines
from icd.defaults import FS_HZ
from protocols.campaign import PROTOCOLS, campaign_excitation
from protocols.definition import Axis, TestDefinition, builtin_definitions, load_definition
from protocols.reach import OutsideWorkspace, workspace_problem

__all__ = ["EXCLUDED", "EXCLUDED_AXES", "EXCLUDED_FOR_TEST", "OPTION_NAMES", "CampaignOptions", "bounds",
           "given", "problem_for_test"]


def given(**fields: Any) -> dict[str, Any]:
    """The JSON Schema of an object whose ``fields`` are present and match their schemas."""
    return {"properties": fields, "required": sorted(fields)}


#: Options that cannot go together: (schema of the combination, why).
EXCLUDED: tuple[tuple[dict[str, Any], str], ...] = (
    (given(signal={"const": "random"}, match={"const": "peak"}),
     "excitation.match = 'peak' applies to a multisine"),
    (given(signal={"const": "random"}, lines={"const": "random-odd"}),
     "excitation.lines applies to a multisine: set signal to 'multisine' or lines to 'all'"),
    ({**given(precision_deg={"type": "number"}),
      "not": given(precision_db={"type": "number"})},
     "precision_deg needs precision_db"),
    (given(axis={"type": "string"}, axes={}),
     "axis and axes: give one (axes lists every axis the seat moves along)"),
)

_DEFINITIONS = builtin_definitions()
_MULTISINE_ONLY = tuple(t for t, d in _DEFINITIONS.items() if d.second is not None)
_SEAT_ONLY = tuple(t for t, d in _DEFINITIONS.items() if d.moves_along is not None)
_HANDS_OFF = tuple(t for t, d in _DEFINITIONS.items() if not d.needs_task)
_RECORD_GRID_S = tuple(2.0 + 0.25 * i for i in range(393))  # the record_s option's values


@lru_cache(maxsize=None)
def _most_axes(band_hz: tuple[float, float], lines: str) -> tuple[int, ...]:
    """Per record length of :data:`_RECORD_GRID_S`, the most axes that can share a
    multisine's lines there (:func:`~analysis.multisine.interleave`'s conditions: four lines
    each, and room below the set for a line of each axis's pattern)."""
    most = []
    for record_s in _RECORD_GRID_S:
        k = int(round(record_s * 1000))  # any n works: the lines depend on record_s only
        ks, _ = multisine_lines(k, k / record_s, band_hz, lines)
        by_count = ks.size // INTERLEAVED_MIN_LINES
        by_room = (ks[0] - 1) // (ks[1] - ks[0]) + 1 if ks.size > 1 else 0
        most.append(min(by_count, by_room))
    return tuple(most)


def _axes_cannot_share(tests: Iterable[str]) -> tuple[dict[str, Any], str]:
    """One rule refusing ``axes`` where the multisine's lines are too few for that many axes
    (a flat alternative per test, line set and number of axes: the API schema's generators
    take one ``not`` of alternatives, not many ``not``), and what it says: the record length
    each number of axes needs. An option left out, or null, is its default — a multisine
    (``axes`` implies it), all lines, the definition's record length."""
    cases, least = [], {}
    for test in tests:
        d = _DEFINITIONS[test]
        for lines in ("all", "random-odd"):
            most = _most_axes(d.excitation.band_hz, lines)
            for n in range(2, 7):
                bad = [r for r, m in zip(_RECORD_GRID_S, most) if m < n]
                if not bad:
                    continue
                good = [r for r in _RECORD_GRID_S if r > max(bad)]
                least[n, lines] = max(least.get((n, lines), 0.0), good[0] if good else 1e9)
                default_bad = d.acquisition.record_s in bad
                cases.append({"properties": {
                    "test": {"const": test}, "axes": {"minItems": n, "maxItems": n},
                    "record_s": {"enum": [*bad, None] if default_bad else bad},
                    "lines": {"enum": ["all", None]} if lines == "all" else {"const": lines},
                    "signal": {"enum": ["multisine", None]}},
                    "required": ["test", "axes", *(() if default_bad else ("record_s",)),
                                 *(() if lines == "all" else ("lines",))]})
    needs = "; ".join(f"{n} axes {least[n, 'all']:g} s ({least[n, 'random-odd']:g} s on "
                      "random-odd lines)" for n in range(2, 7) if (n, "all") in least)
    return ({"anyOf": cases},
            "too many axes for the multisine's lines at that record length (each axis needs "
            f"lines on both sides of the set, some below the band): set record_s to at least "
            f"{needs}")


#: Options (and a task) a test cannot run: (schema with ``test``, why).
EXCLUDED_FOR_TEST: tuple[tuple[dict[str, Any], str], ...] = (
    (given(signal={"const": "random"}, test={"enum": list(_MULTISINE_ONLY)}),
     f"the combined test ({', '.join(_MULTISINE_ONLY)}) excites with multisines only: set "
     "signal to 'multisine' or leave it out"),
    (given(test={"enum": list(_HANDS_OFF)}, task={"type": "string"}),
     f"{', '.join(_HANDS_OFF)} has no task: the pilot's hands are off the grip"),
    (given(test={"not": {"enum": list(_SEAT_ONLY)}},
           axis={"type": "string", "not": {"const": "heave"}}),
     f"axis applies to the tests that move the seat alone ({', '.join(_SEAT_ONLY)}): the "
     "shaker's tests have none"),
    (given(test={"not": {"enum": list(_SEAT_ONLY)}}, axes={}),
     f"axes applies to the tests that move the seat alone ({', '.join(_SEAT_ONLY)}): the "
     "shaker's tests have none"),
    *((given(test={"const": t}, match={"const": "peak"}),
       f"{t}: excitation.match = 'peak' cannot run: {d.excitation.peak_refused}; use "
       "match = 'rms'")
      for t, d in _DEFINITIONS.items() if d.excitation.peak_refused),
    EXCLUDED_AXES := _axes_cannot_share(_SEAT_ONLY),
)


def _said(err: dict[str, Any], spell: Callable[[str], str]) -> str:
    """One validation error of the options: the option and value, or the rule alone."""
    why = err["msg"].removeprefix("Value error, ")
    if not err["loc"]:
        return why
    return f"{spell(str(err['loc'][0]))}: {err['input']!r} is not allowed: {why}"


def _first_match(rules: Iterable[tuple[dict[str, Any], str]], doc: dict[str, Any]
                 ) -> str | None:
    # JSON's arrays (a tuple is none to a JSON Schema validator)
    doc = {k: list(v) if isinstance(v, tuple) else v for k, v in doc.items() if v is not None}
    return next((why for schema, why in rules if Draft202012Validator(schema).is_valid(doc)),
                None)


def problem_for_test(test: str, doc: dict[str, Any]) -> str | None:
    """Why test ``test`` cannot run the options (and ``task``) in ``doc``, or None."""
    return _first_match(EXCLUDED_FOR_TEST, {**doc, "test": test})


def _comma_separated(value: Any) -> Any:
    if isinstance(value, str):
        return tuple(a.strip() for a in value.split(","))
    return tuple(value) if isinstance(value, list) else value  # a JSON array, even strict


def _each_once(axes: tuple[str, ...]) -> tuple[str, ...]:
    if len(set(axes)) != len(axes):
        raise ValueError(f"{', '.join(axes)}: each axis once")
    return axes


#: two or more platform axes, each once, as a list or one comma-separated string
#: (``heave,surge,pitch``)
AxisList = Annotated[tuple[Axis, ...],
                     Field(min_length=2, max_length=6, json_schema_extra={"uniqueItems": True}),
                     BeforeValidator(_comma_separated), AfterValidator(_each_once)]


class CampaignOptions(BaseModel):
    """A test's settings a caller may choose; None (left out) keeps the definition's own."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    averages: int | None = Field(None, ge=2, le=600, description=(
        "Welch averages, or multisine periods (default: the test's, 60)"))
    record_s: float | None = Field(None, ge=2.0, le=100.0, multiple_of=0.25, description=(
        "record length, s: ≥ 2 s (the band starts at 0.5 Hz) in steps of 0.25 s (a whole "
        "number of samples at any rig rate the bench supports; default 10)"))
    overlap: float | None = Field(None, ge=0.0, le=0.9, description=(
        "Welch segment overlap (default 0)"))
    level: float | None = Field(None, gt=0.0, le=20.0, description=(
        "excitation rms over the band: N of stinger force, or m/s² of seat acceleration"))
    signal: Literal["random", "multisine"] | None = Field(None, description=(
        "random (the paper's protocol, the default) or multisine (periodic, one period per "
        "record)"))
    lines: Literal["all", "random-odd"] | None = Field(None, description=(
        "multisine lines: all, or random-odd (distortion measured on the unexcited lines; "
        "implies multisine)"))
    match: Literal["rms", "peak"] | None = Field(None, description=(
        "multisine level: the random test's rms (default) or its peak (higher rms, same "
        "actuator and envelope peaks; implies multisine)"))
    precision_db: float | None = Field(None, ge=0.01, le=20.0, description=(
        "stop once every line's 95 % gain bound is within ±dB (averages is the ceiling)"))
    precision_deg: float | None = Field(None, ge=0.01, le=90.0, description=(
        "… and its 95 % phase bound within ±degrees (needs precision_db)"))
    axis: Axis | None = Field(None, description=(
        "the platform axis b2fol and bdft move the seat along: surge, sway, heave (the "
        "default), roll, pitch or yaw; the FRF's input is the seat IMU's specific force along "
        "a translation, the angular acceleration about a rotation"))

    axes: AxisList | None = Field(None, description=(
        "several platform axes b2fol and bdft move the seat along at once, comma-separated "
        "(heave,surge,pitch), each with its own FRF: a multisine (the default) plays each "
        "axis on its own interleaved lines, the first with the set's ends; signal = random "
        "drives each independently and separates them by the multi-input estimator"))

    @model_serializer(mode="wrap")
    def _without_default_axis(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # heave-only documents (a study's protocol, a run's options) read as before six axes
        out = handler(self)
        for name in ("axis", "axes"):
            if out.get(name) is None:
                out.pop(name, None)
        return out

    @model_validator(mode="after")
    def _compatible(self) -> CampaignOptions:
        why = _first_match(EXCLUDED, self.model_dump())
        if why:
            raise ValueError(why)
        return self

    @classmethod
    def parse(cls, values: dict[str, Any], spell: Callable[[str], str] = str
              ) -> CampaignOptions:
        """The options in ``values``; ``ValueError`` says each refusal: ``record_s: 2.3 is not
        allowed: …`` for a value (the option's name as ``spell`` gives it: ``--record-s``),
        the rule for a combination."""
        try:
            return cls(**values)
        except ValidationError as exc:
            raise ValueError("; ".join(_said(e, spell) for e in exc.errors(include_url=False))
                             ) from None

    @classmethod
    def check_value(cls, name: str, value: Any) -> Any:
        """``value`` if option ``name`` allows it, alone (its type and bounds, not the rules
        of combination); ``ValidationError`` otherwise."""
        return _value_adapter(name).validate_python(value)

    def options(self) -> CampaignOptions:
        """The campaign options alone (of a model that adds fields to them: a request, a
        study's protocol)."""
        return CampaignOptions(**{k: getattr(self, k) for k in OPTION_NAMES})

    def chosen(self) -> dict[str, Any]:
        """The options given (not None)."""
        return {k: v for k, v in self.model_dump().items() if v is not None}

    def definitions(self, tests: Iterable[str], *, protocol: str | None = None,
                    fs_hz: float = FS_HZ, notes: list[str] | None = None
                    ) -> dict[str, TestDefinition]:
        """The definitions of ``tests`` with these options; ``protocol`` (a campaign's:
        ``separate`` or ``combined``) applies its rules (module docstring), and what it
        changed is appended to ``notes``. ``ValueError`` names what cannot run."""
        signal = self.signal or ("multisine" if self.lines or self.match or self.axes
                                 else None)
        if protocol == "combined":
            if self.signal == "random":
                raise ValueError("the combined campaign measures with multisines: drop "
                                 "signal = 'random'")
            signal = "multisine"
        elif protocol is not None and protocol not in PROTOCOLS:
            raise ValueError(f"unknown campaign protocol {protocol!r}: one of "
                             f"{', '.join(PROTOCOLS)}")
        excitation = {"level_rms": self.level, "signal": signal, "lines": self.lines,
                      "match": self.match}
        out: dict[str, TestDefinition] = {}
        if protocol is not None and self.axis not in (None, "heave"):
            raise ValueError(f"axis {self.axis!r}: a campaign decomposes the heave H_BDFT; "
                             "run b2fol and bdft alone along another axis")
        if protocol is not None and self.axes is not None:
            raise ValueError(f"axes {','.join(self.axes)}: a campaign decomposes the heave "
                             "H_BDFT; run b2fol and bdft alone along several axes")
        for test in tests:
            if protocol is None:
                problem = problem_for_test(test, {**self.chosen(), "signal": signal})
                if problem:
                    raise ValueError(problem)
            d = load_definition(test).with_acquisition(
                averages=self.averages, record_s=self.record_s, overlap=self.overlap,
                precision_db=self.precision_db, precision_deg=self.precision_deg)
            if protocol is None:
                out[test] = d.with_excitation(**excitation).with_axis(self.axis).with_axes(
                    self.axes)
            else:
                out[test], note = campaign_excitation(d, **excitation)
                if note and notes is not None:
                    notes.append(note)
            problem = out[test].problem_at(fs_hz)
            if problem:
                raise ValueError(problem)
            problem = workspace_problem(out[test])
            if problem:
                raise OutsideWorkspace(problem)
        return out


@lru_cache(maxsize=None)
def _value_adapter(name: str) -> TypeAdapter:
    field = CampaignOptions.model_fields[name]
    return TypeAdapter(Annotated[field.annotation, *field.metadata] if field.metadata
                       else field.annotation)


#: the options' names, in the order they are documented
OPTION_NAMES = tuple(CampaignOptions.model_fields)


def bounds(name: str) -> dict[str, float]:
    """The numeric bounds of option ``name`` (``ge``, ``gt``, ``le``, ``multiple_of``)."""
    out: dict[str, float] = {}
    for m in CampaignOptions.model_fields[name].metadata:
        for key in ("ge", "gt", "le", "lt", "multiple_of"):
            if getattr(m, key, None) is not None:
                out[key] = getattr(m, key)
    return out
