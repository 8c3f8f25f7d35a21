"""Recording from the operator console in chromium: Record, the elapsed time, Stop, and the
download link, which fetches a complete MCAP of the session through the API's port.
Screenshot: test-artifacts/console_recording.png."""

from __future__ import annotations

import re
import time

from mcap.reader import make_reader

from tests.browser.test_console_browser import VIEWPORT, _settle
from tests.polling import wait_for


def test_record_stop_and_download_from_the_console(browser, one_port, artifacts, tmp_path):
    c, loop, console_url, _ = one_port
    pg = browser.new_page(viewport=VIEWPORT, accept_downloads=True)
    try:
        pg.goto(console_url)
        pg.wait_for_selector("canvas", timeout=30_000)
        record = pg.get_by_role("button", name="Record", exact=True)
        record.wait_for(timeout=30_000)
        _settle(pg, min_s=1.0)
        record.click()
        stop = pg.get_by_role("button", name="Stop recording")
        stop.wait_for(timeout=15_000)

        def elapsed() -> float:
            m = re.search(r"recording ([0-9.]+) s", pg.inner_text("body"))
            return float(m.group(1)) if m else 0.0

        assert wait_for(lambda: elapsed() >= 1.5, timeout=20.0)  # the elapsed time counts up
        pg.screenshot(path=str(artifacts / "console_recording.png"), timeout=60_000)
        stop.click()
        record.wait_for(timeout=15_000)
        assert wait_for(lambda: "stopped" in pg.inner_text("body"), timeout=10.0)
        link = pg.get_by_text(re.compile(r"download .*\.mcap"))
        with pg.expect_download(timeout=30_000) as dl:
            link.click()
        path = tmp_path / "got.mcap"
        dl.value.save_as(path)
        with path.open("rb") as f:
            reader = make_reader(f)
            topics = {ch.topic for ch in reader.get_summary().channels.values()}
            n = reader.get_summary().statistics.message_count
        assert {"/constraints", "/controller", "/psm_left/measured_js"} <= topics and n > 1000
        time.sleep(0.2)
    finally:
        pg.close()
