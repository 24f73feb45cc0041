"""One campaign-options model: the command line, the API, a sweep's grid and a study's protocol
accept and refuse the same values (hypothesis, over the model's bounds and past them)."""

from __future__ import annotations

import typer
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from rich.console import Console

from bench.commands.options import campaign_options
from bench.service.schemas import RunIn
from bench.study.design import Protocol
from bench.sweep.design import Grid
from protocols.options import OPTION_NAMES, CampaignOptions, bounds


def _numbers(name: str, integer: bool) -> st.SearchStrategy:
    """Values about the option's bounds: inside, on them and past them."""
    b = bounds(name)
    lo = b.get("ge", b.get("gt", 0.0))
    hi = b["le"]
    edges = [lo, hi, lo - 1, hi + 1]
    if integer:
        return st.one_of(st.integers(int(lo) - 3, int(hi) + 3), st.sampled_from(
            [int(e) for e in edges]))
    step = b.get("multiple_of")
    inside = st.floats(lo, hi, allow_nan=False)
    if step:
        inside = st.one_of(inside, st.integers(int(lo / step), int(hi / step)).map(
            lambda i: i * step))
    return st.one_of(inside, st.sampled_from([float(e) for e in edges]),
                     st.floats(lo - 50, hi + 50, allow_nan=False))


def _values(name: str) -> st.SearchStrategy:
    annotation = str(CampaignOptions.model_fields[name].annotation)
    if "Literal" in annotation:
        allowed = [a for a in CampaignOptions.model_fields[name].annotation.__args__[0]
                   .__args__]
        return st.sampled_from([*allowed, "sideways"])
    return _numbers(name, "int" in annotation)


OPTIONS = st.fixed_dictionaries({}, optional={name: _values(name) for name in OPTION_NAMES})


def _accepted(make) -> bool:
    try:
        make()
    except (ValidationError, ValueError, typer.Exit):
        return False
    return True


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(OPTIONS)
def test_the_four_entry_points_accept_and_refuse_alike(values):
    quiet = Console(file=open("/dev/null", "w"))  # noqa: SIM115 - closed with the console
    model = _accepted(lambda: CampaignOptions(**values))
    entry_points = {
        "command line": _accepted(lambda: campaign_options(quiet, **values)),
        "POST /runs": _accepted(lambda: RunIn.model_validate(
            {"test": "bdft", "subject_id": 1, **values})),
        "sweep grid": _accepted(lambda: Grid(**{k: [v] for k, v in values.items()}))
        and _accepted(lambda: CampaignOptions.parse(values)),  # the design's check
        "study protocol": _accepted(lambda: Protocol(**values)),
    }
    quiet.file.close()
    assert entry_points == dict.fromkeys(entry_points, model), values
