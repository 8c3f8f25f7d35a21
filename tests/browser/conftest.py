"""Browser fixtures: Debian's chromium driven by Playwright, a console served in-process.

Chromium comes from apt (``.ci/run`` installs it when /usr/bin/chromium is
missing); Playwright's own browser download is never used. Without chromium or
the playwright package these tests skip locally and fail under CI (CI=true).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("VFI_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def _missing(what: str):
    if os.environ.get("CI"):
        pytest.fail(f"{what} (CI must provide it: see .ci/run)")
    pytest.skip(what)


@pytest.fixture(scope="session")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("the playwright package is not installed (pip install '.[test]')")
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        _missing(f"no chromium at {CHROMIUM} (apt-get install -y chromium)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="module")
def one_port():
    """A session served as `vfi-teleop serve` serves it: its console reached only through the
    API's port (its console_url). Yields (Console, control loop, console_url, watch_url)."""
    import httpx

    from app.console import Console
    from app.service.registry import Registry
    from app.web.app import running

    reg = Registry(console_factory=Console)
    try:
        with running(reg, "127.0.0.1", 0) as srv:
            body = httpx.post(f"http://127.0.0.1:{srv.port}/api/sessions", json={"realtime": True}, timeout=30).json()
            live = reg.peek(body["id"])
            yield live.console, live.loop, body["console_url"], body["watch_url"]
    finally:
        reg.close()
