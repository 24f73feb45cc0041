"""Property-based sweep of every endpoint: malformed or out-of-range input never yields a 5xx."""

from __future__ import annotations

import re

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=20),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=10), children, max_size=4),
    max_leaves=12)

FIELDS = ["code", "sex", "age_years", "mass_kg", "height_m", "notes", "test", "subject_id",
          "averages", "record_s", "overlap", "level"]
bodies = st.one_of(
    json_values,
    st.dictionaries(st.sampled_from(FIELDS), json_values, max_size=8),
    st.fixed_dictionaries({"test": st.sampled_from(["cd", "fdft", "b2fol", "bdft", "x"]),
                           "subject_id": st.integers(-3, 5),
                           "averages": st.integers(-5, 1000) | st.none(),
                           "record_s": st.floats(-1, 500) | st.none()}),
)
path_values = st.one_of(st.integers(-5, 10**9).map(str), st.text(
    alphabet=st.characters(whitelist_categories=("L", "N"), max_codepoint=0x2FF),
    min_size=1, max_size=12))


def test_no_endpoint_answers_5xx(live):
    client = live.client("operator")
    spec = client.get("/openapi.json").json()
    routes = [(path, method) for path, ops in spec["paths"].items() for method in ops
              if path != "/events"]
    client.post("/subjects", json={"code": "Z1", "sex": "male", "age_years": 30,
                                   "mass_kg": 70, "height_m": 1.8})

    @settings(max_examples=150, deadline=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture,
                                     HealthCheck.too_slow])
    @given(route=st.sampled_from(routes), body=bodies, value=path_values,
           raw=st.booleans())
    def sweep(route, body, value, raw):
        path, method = route
        url = re.sub(r"\{[^}]+\}", value, path)
        if method == "get":
            r = client.get(url)
        elif raw:
            r = client.request(method.upper(), url, content=repr(body).encode(),
                               headers={"Content-Type": "application/json"})
        else:
            r = client.request(method.upper(), url, json=body)
        assert r.status_code < 500, (method, url, body, r.status_code, r.text[:300])
        if 400 <= r.status_code < 500:
            assert r.headers["content-type"].startswith("application/json")
            assert "detail" in r.json()

    sweep()
    live.manager.estop()
    live.manager.wait(60)
