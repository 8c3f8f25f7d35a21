"""Tasks for the sweep's fault tests (imported by Ray's workers: the tests put the project's
folder on their PYTHONPATH)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def killable(task: dict, scene, record) -> dict:
    """Writes its pid to ``task['dir']/pid_<beta>``; the run of beta == task['victim'] waits
    there (to be killed) the first time, then finishes."""
    d = Path(task["dir"])
    b = scene.controller.beta
    marker = d / f"started_{b}"
    first = not marker.exists()
    marker.write_text(str(os.getpid()))
    with (d / "attempts").open("a") as f:
        f.write(f"{b}\n")
    if b == task["victim"] and first:
        (d / "victim_pid").write_text(str(os.getpid()))
        time.sleep(120)  # the test kills this process long before
    if b == task.get("raises"):
        raise RuntimeError(f"this run raises at beta = {b}")
    return {"beta_squared": b * b}
