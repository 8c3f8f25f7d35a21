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


def until(check, timeout: float, what: str):
    """Poll ``check`` until it returns a truthy value (returned) or ``timeout`` s pass
    (TimeoutError saying ``what`` was waited for)."""
    value = wait_for(check, timeout, period=0.1)
    if not value:
        raise TimeoutError(what)
    return value
