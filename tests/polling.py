"""Polling helper for tests that watch a background thread or server."""

from __future__ import annotations

import time


def wait_for(pred, timeout=5.0, period=0.02):
    """Poll ``pred`` until it returns a truthy value or ``timeout`` s pass; return the last value."""
    end = time.monotonic() + timeout
    value = pred()
    while not value and time.monotonic() < end:
        time.sleep(period)
        value = pred()
    return value
