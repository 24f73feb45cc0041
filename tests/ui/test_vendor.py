"""Vendored front-end files: each listed with its licence, each matching its checksum, and the
page loading nothing from outside the service."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

VENDOR = Path(__file__).resolve().parents[2] / "bench" / "service" / "static" / "vendor"
TEMPLATES = VENDOR.parents[1] / "templates"


def test_every_vendored_file_matches_its_sha256():
    lines = (VENDOR / "SHA256SUMS").read_text().split("\n")
    sums = dict(reversed(line.split("  ", 1)) for line in lines if line.strip())
    on_disk = {p.name for p in VENDOR.iterdir()} - {"SHA256SUMS", "README.md"}
    assert on_disk == set(sums), "every vendored file is in the manifest and nothing else"
    for name, digest in sums.items():
        assert hashlib.sha256((VENDOR / name).read_bytes()).hexdigest() == digest, name
    readme = (VENDOR / "README.md").read_text()
    for lic in ("LICENSE.htmx", "LICENSE.htmx-ext-sse", "LICENSE.uplot"):
        assert lic in readme and (VENDOR / lic).stat().st_size > 100


def test_the_page_loads_nothing_from_outside():
    templates = sorted(TEMPLATES.glob("*.html"))
    # the page's own templates are all here (a moved folder must not leave nothing to check)
    assert {"base.html", "index.html", "signin.html"} <= {t.name for t in templates}
    urls = {t.name: re.findall(r'(?:src|href)="([^"]+)"', t.read_text()) for t in templates}
    assert any(u.startswith("/static/vendor/") for u in urls["base.html"])  # scripts found
    for name, found in urls.items():
        for url in found:
            assert url.startswith(("/", "#", "data:")) or "{{" in url, f"{name}: {url}"
