"""The service is laid out as FastAPI's docs lay one out: one router per resource, and no
function long enough to hide a second job (the app factory is a short assembly)."""

from __future__ import annotations

import ast
from pathlib import Path

from bench.service.api import create_app

SERVICE = Path(__file__).resolve().parents[2] / "bench" / "service"
MAX_LINES = 60


def _functions(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.end_lineno - node.lineno + 1


def test_no_function_of_the_service_is_longer_than_60_lines():
    long = {f"{p.relative_to(SERVICE)}:{name}": n for p in SERVICE.rglob("*.py")
            for name, n in _functions(p) if n > MAX_LINES}
    assert long == {}
    assert dict(_functions(SERVICE / "api.py"))["create_app"] <= 30


def test_every_api_route_belongs_to_a_tagged_router(tmp_path):
    from bench.service.config import ServiceConfig

    app = create_app(ServiceConfig(data_dir=tmp_path / "d", tokens_file=tmp_path / "t.json"))
    ops = [op for path in app.openapi()["paths"].values() for op in path.values()]
    assert len(ops) >= 15 and all(len(op.get("tags", ())) == 1 for op in ops)
