"""A real browser (Debian's chromium, driven by Playwright with ``executable_path``; never a
browser download) against ``bench serve``'s app on 127.0.0.1."""

from __future__ import annotations

import shutil

import pytest
from playwright.sync_api import sync_playwright

from tests.service.conftest import LiveServer

CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def watched_page(ctx):
    """A new page of ``ctx`` that keeps every console error and uncaught exception in
    ``page.console_errors``, for the tests to assert on."""
    page = ctx.new_page()
    page.console_errors = []
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda exc: page.console_errors.append(f"uncaught: {exc}"))
    return page


@pytest.fixture(scope="module")
def browser():
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    assert path, "Debian's chromium is needed (make test installs it: apt-get install chromium)"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = LiveServer(tmp_path_factory.mktemp("ui")).start()
    yield s
    s.stop()


@pytest.fixture
def page_as(browser, server, tmp_path):
    """``page_as(role, width, height)``: a fresh browser context signed in with that role."""
    contexts = []

    def open_page(role: str, width: int = 1280, height: int = 800):
        ctx = browser.new_context(viewport={"width": width, "height": height})
        contexts.append(ctx)
        page = watched_page(ctx)
        page.goto(server.url + "/")
        page.fill("input[name=token]", server.tokens[role])
        page.click("text=Sign in")
        page.wait_for_selector("#rig-estop")
        return page

    yield open_page
    for ctx in contexts:
        ctx.close()
