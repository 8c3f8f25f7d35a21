"""`vfi-teleop experiment`: the paper's Section V experiments in simulation.

dvrk-beta (Sec. V-A): the right tool holds its pose on the central peg; a scripted
left master carries the triangle clockwise over the pegs P1 -> P2 -> P3 -> P4 -> P5.
P1 is the bottom-right peg, closest to the right tool. P5 closes the circle at P1,
but pressed against the right tool: its target is chosen (by bisection, with the
shaft-shaft constraint switched off in a probe session) so that reaching it would
bring the two shafts ``overlap`` = 10 mm closer than their safe distance allows.
So P1..P4 need no pushing and P5 is reachable only by pushing into the right shaft,
run once for each beta.

infant (Sec. V-B): a scripted bimanual peg transfer inside the safety cuboid that
also presses each tool tip against cuboid walls and each shaft against its entry
sphere.

Both write CSV time series and PNG plots like the paper's figures with --out.
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from controller.distances import segment_to_segment_pair

from .scene import load_scene
from .session import Session

DVRK_SCENE = "dvrk_peg_transfer"
INFANT_SCENE = "infant_peg_transfer"


class Progress:
    """A one-line progress bar on a terminal (stderr); silent when not a terminal."""

    def __init__(self, total: int, label: str, stream=sys.stderr):
        self.total, self.label, self.stream = max(total, 1), label, stream
        self.enabled = hasattr(stream, "isatty") and stream.isatty()
        self._last = -1

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * done / self.total)
        if pct != self._last:
            self._last = pct
            bar = "#" * (pct // 4)
            self.stream.write(f"\r{self.label:<24} [{bar:<25}] {pct:3d}%")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class Trace:
    """Time series sampled during a run (SI units)."""

    columns: list[str]
    rows: list[list[float]] = field(default_factory=list)

    def add(self, values: list[float]) -> None:
        self.rows.append(values)

    def col(self, name: str) -> np.ndarray:
        i = self.columns.index(name)
        return np.array([r[i] for r in self.rows])

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            w.writerows(self.rows)


def _master_for_slave_target(session: Session, master: str, t_slave: np.ndarray) -> np.ndarray:
    """The master position whose mapped slave target is t_slave (inverse of the mapping)."""
    m = session.masters[master]
    t_d, _ = m.mapping.desired(m.position, m.wxyz)
    return m.position + m.mapping.to_master(np.asarray(t_slave) - t_d)


def drive(session: Session, master: str, waypoints: list[np.ndarray], speed: float, hold: float,
          sample: Callable[[], None], progress: Callable[[], None] | None = None,
          sample_every: int = 10) -> list[int]:
    """Move a master so its slave target goes through ``waypoints`` (m, slave frame)
    at ``speed`` (m/s, slave side) and holds ``hold`` s at each; returns the step
    index at the end of each hold."""
    dt = session.params.dt
    m = session.masters[master]
    ends = []
    start = m.mapping.desired(m.position, m.wxyz)[0]
    for wp in waypoints:
        wp = np.asarray(wp, float)
        n_move = max(1, int(math.ceil(np.linalg.norm(wp - start) / speed / dt)))
        n_hold = int(round(hold / dt))
        for i in range(n_move + n_hold):
            s = min(1.0, (i + 1) / n_move)
            s = 0.5 - 0.5 * math.cos(math.pi * s)  # smooth start and stop
            target = start + s * (wp - start)
            session.set_master_pose(master, _master_for_slave_target(session, master, target), m.wxyz)
            session.step(1)
            if session.steps % sample_every == 0:
                sample()
            if progress is not None:
                progress()
        ends.append(session.steps)
        start = wp
    return ends


# ---------------------------------------------------------------------- dvrk-beta

PEG_ORDER = ("P1", "P2", "P3", "P4")
PEGS_XY = {"P1": (0.010, 0.013), "P2": (-0.030, 0.013), "P3": (-0.030, 0.043), "P4": (0.010, 0.043)}
HOLD_HEIGHT = 0.045  # m: tip 15 mm above the peg tops (30 mm pegs), clear of the right shaft at P1
TRANSIT_HEIGHT = 0.060  # m


def _probe_distance(scene, target: np.ndarray, steps: int = 300) -> float:
    """Shaft-shaft distance (m) the left tool would reach at ``target`` with no shaft constraint."""
    s = Session(scene)
    s.set_constraint_enabled("shaft_shaft", False)
    m = s.masters["left"]
    s.set_master_pose("left", _master_for_slave_target(s, "left", target), m.wxyz)
    s.step(steps)
    return math.sqrt(segment_to_segment_pair(s.kins[0].shaft, s.kins[1].shaft).D)


def dvrk_waypoints(overlap: float = 0.010) -> tuple[list[np.ndarray], float]:
    """Left-tool targets P1..P4 (hold height) and the pushing target P5; returns (targets, P5's
    probe distance). P5 lies on the way from P1 toward the right tool's wrist, where the probe
    shaft distance is d_safe - overlap (bisection)."""
    scene = load_scene(DVRK_SCENE)
    d_safe = next(c.d_safe for c in scene.constraints if c.id == "shaft_shaft")
    pegs = [np.array([*PEGS_XY[p], HOLD_HEIGHT]) for p in PEG_ORDER]
    s = Session(scene)
    p1 = pegs[0]
    wrist_right = s.kins[1].shaft.b.t
    # aim the left wrist at the right wrist: tip target = right wrist + (left tip - left wrist)
    s.set_constraint_enabled("shaft_shaft", False)
    s.set_master_pose("left", _master_for_slave_target(s, "left", p1), s.masters["left"].wxyz)
    s.step(300)
    far = wrist_right + (s.kins[0].tip.t - s.kins[0].shaft.b.t)
    want = max(d_safe - overlap, 0.0) + 2e-4
    lo, hi = 0.0, 1.0  # fraction of the way p1 -> far
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if _probe_distance(scene, p1 + mid * (far - p1)) > want:
            lo = mid
        else:
            hi = mid
    p5 = p1 + hi * (far - p1)
    return pegs + [p5], _probe_distance(scene, p5)


def run_dvrk_beta(betas=(0.5, 0.99, 0.01), out: Path | None = None, speed: float = 0.04,
                  hold: float = 1.0, overlap: float = 0.010) -> dict:
    """Sec. V-A for each beta; JSON-ready results (mm and N in the report fields)."""
    targets, probe_d = dvrk_waypoints(overlap)
    transit = [np.array([t[0], t[1], TRANSIT_HEIGHT]) for t in targets]
    path: list[np.ndarray] = []
    for i, t in enumerate(targets):  # up, across, down to each target
        if i > 0:
            path += [transit[i - 1], transit[i]]
        path.append(t)
    scene = load_scene(DVRK_SCENE)
    d_safe = next(c.d_safe for c in scene.constraints if c.id == "shaft_shaft")
    runs = []
    total = 0
    for b in betas:
        s = Session(scene)
        s.set_params(beta=b)
        trace = Trace(["t", "left_x", "left_y", "left_z", "right_x", "right_y", "right_z",
                       "left_error", "right_error", "force_left", "shaft_distance"])

        def sample(s=s, trace=trace):
            sn_left, sn_right = s.kins[0].tip.t, s.kins[1].tip.t
            e_l = float(np.linalg.norm(sn_left - s.targets[0].t_d))
            e_r = float(np.linalg.norm(sn_right - s.targets[1].t_d))
            d = math.sqrt(segment_to_segment_pair(s.kins[0].shaft, s.kins[1].shaft).D)
            trace.add([s.t, *sn_left, *sn_right, e_l, e_r, float(np.linalg.norm(s.masters["left"].force)), d])

        bar = Progress(1, f"dvrk-beta beta={b}")
        steps_est = sum(int(np.linalg.norm(path[i] - (path[i - 1] if i else s.kins[0].tip.t)) / speed / s.params.dt)
                        for i in range(len(path))) + int(len(path) * hold / s.params.dt)
        bar.total = max(steps_est, 1)
        count = [0]

        def tick(bar=bar, count=count):
            count[0] += 1
            if count[0] % 200 == 0:
                bar.update(count[0])

        ends = drive(s, "left", path, speed, hold, sample, tick)
        bar.close()
        total += s.steps
        # the hold ends at each target (every third waypoint after the first)
        target_ends = [ends[0]] + [ends[3 * i] for i in range(1, len(targets))]
        times = trace.col("t")
        reached = 0
        for k, step_end in enumerate(target_ends):
            i = int(np.searchsorted(times, step_end * s.params.dt) - 1)
            tip = np.array([trace.col(c)[i] for c in ("left_x", "left_y", "left_z")])
            if np.linalg.norm(tip - targets[k]) <= 0.002:
                reached += 1
        runs.append({
            "beta": b,
            "left_error_mm": 1e3 * trace.col("left_error")[-1],
            "right_error_mm": 1e3 * trace.col("right_error")[-1],
            "peak_force_n": float(trace.col("force_left").max()),
            "final_force_n": float(trace.col("force_left")[-1]),
            "min_shaft_distance_mm": 1e3 * float(trace.col("shaft_distance").min()),
            "safe_shaft_distance_mm": 1e3 * d_safe,
            "pegs_reached": reached,
            "failed_solves": s.failed_solves,
        })
        if out is not None:
            trace.write_csv(out / f"dvrk_beta_{b}.csv")
            runs[-1]["_trace"] = trace
    result = {"experiment": "dvrk-beta", "overlap_mm": 1e3 * overlap,
              "p5_probe_shaft_distance_mm": 1e3 * probe_d, "steps": total, "runs": runs}
    if out is not None:
        from .plots import plot_dvrk_beta

        plot_dvrk_beta(result, targets, out)
        for r in runs:
            r.pop("_trace", None)
    return result
