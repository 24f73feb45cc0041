"""The page every HTML report of the bench is (the campaign's, a prediction's, a sweep's, a
study's): one Jinja2 template, ``bench/templates/report.html``, with the head, the style and
the heading; each report gives its title and its body (HTML it has escaped itself)."""

from __future__ import annotations

from pathlib import Path

from jinja2 import Environment, PackageLoader, select_autoescape
from markupsafe import Markup

__all__ = ["write_report_page"]

_ENV = Environment(loader=PackageLoader("bench", "templates"),
                   autoescape=select_autoescape(["html"]))


def write_report_page(path: Path, *, title: str, heading: str, body: str,
                      wide: bool = False) -> Path:
    """Write the report at ``path`` (UTF-8): ``title`` and ``heading`` are escaped, ``body``
    is trusted markup; ``wide`` for tables of many columns."""
    page = _ENV.get_template("report.html").render(title=title, heading=heading,
                                                   body=Markup(body), wide=wide)
    path.write_text(page, encoding="utf-8")
    return path
