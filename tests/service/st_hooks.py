"""schemathesis hooks for tests/service/test_contract.py (``SCHEMATHESIS_HOOKS``): every JSON
response and every server-sent event the fuzzer gets must be strict JSON (no ``NaN``,
``Infinity``). Each checked body is counted in the file ``BENCH_STRICT_JSON_LOG`` names, so the
test can tell that the check ran."""

from __future__ import annotations

import os

import schemathesis

from analysis import strict_json


def _content_type(response) -> str:
    for name, values in response.headers.items():
        if name.lower() == "content-type":
            return values[0].split(";")[0].strip().lower()
    return ""


@schemathesis.check
def strict_json_bodies(ctx, response, case) -> None:
    """A JSON body, or each ``data:`` of an event stream, parses with a strict parser."""
    kind = _content_type(response)
    if kind == "application/json" and response.content:
        docs = [response.content]
    elif kind == "text/event-stream":
        docs = [line[5:].strip() for line in response.content.decode().splitlines()
                if line.startswith("data:")]
    else:
        return
    for doc in docs:
        try:
            strict_json.loads(doc)
        except ValueError as exc:
            raise AssertionError(f"not strict JSON ({exc}): {str(doc)[:200]}") from exc
    log = os.environ.get("BENCH_STRICT_JSON_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"{kind} {len(docs)}\n")
