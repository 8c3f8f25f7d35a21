"""Live uPlot plots of the last ``WINDOW`` seconds: tracking error per tool (mm),
force per master (N), distance to the limit per constraint (mm; joint limits in
mrad or mm of the nearest joint).

Samples are taken from each rendered snapshot (a new session time only) into
fixed-size ring buffers; the plots are re-sent at ``PLOT_HZ``, not every frame
(each send carries the whole window).
"""

from __future__ import annotations

import numpy as np
import viser
import viser.uplot as uplot

from ..sim.kinds import KIND_OF
from ..sim.snapshot import Snapshot
from .world import constraint_margin

WINDOW = 10.0  # s of history shown
PLOT_HZ = 10.0  # re-sends per second
PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"]


class Ring:
    """The last ``n`` rows of (t, y_1..y_k) in a preallocated array."""

    def __init__(self, n: int, k: int):
        self.buf = np.full((n, k + 1), np.nan)
        self.n, self.count, self.head = n, 0, 0

    def push(self, row) -> None:
        self.buf[self.head] = row
        self.head = (self.head + 1) % self.n
        self.count = min(self.count + 1, self.n)

    def clear(self) -> None:
        self.count, self.head = 0, 0

    def columns(self) -> tuple[np.ndarray, ...]:
        if self.count < self.n:
            rows = self.buf[: self.count]
        else:
            rows = np.concatenate([self.buf[self.head:], self.buf[: self.head]])
        return tuple(np.ascontiguousarray(rows[:, j]) for j in range(rows.shape[1]))


def _series(labels: list[str]) -> tuple:
    out = [uplot.Series(label="t (s)")]
    for j, lab in enumerate(labels):
        out.append(uplot.Series(label=lab, stroke=PALETTE[j % len(PALETTE)], width=1.5))
    return tuple(out)


class Plots:
    """Three uPlot charts fed from snapshots; ``samples`` counts rows pushed (for tests)."""

    def __init__(self, gui: viser.GuiApi, snapshot: Snapshot, zone: dict[str, str], capacity_hz: float = 30.0):
        self.masters = [m.name for m in snapshot.masters]
        driven = {m.robot for m in snapshot.masters}
        self.tools = [r.name for r in snapshot.robots if r.name in driven] or [r.name for r in snapshot.robots]
        self.constraints = [(c.id, c.kind) for c in snapshot.constraints]
        self.zone = zone  # constraint id -> "restricted" | "safe"
        self.capacity_hz = capacity_hz  # samples a second (the console's render rate)
        n = int(WINDOW * capacity_hz * 1.5)
        self.rings = {
            "error": Ring(n, len(self.tools)),
            "force": Ring(n, len(self.masters)),
            "distance": Ring(n, len(self.constraints)),
        }
        labels = {
            "error": [f"{t} (mm)" for t in self.tools],
            "force": [f"{m} (N)" for m in self.masters],
            "distance": [f"{cid} ({'mrad|mm' if KIND_OF[kind].JOINT_SPACE else 'mm'})"
                         for cid, kind in self.constraints],
        }
        titles = {"error": "Tracking error (mm)", "force": "Master force |Gamma| (N)",
                  "distance": "Distance to limit (mm)"}
        self.handles: dict[str, viser.GuiUplotHandle] = {}
        for key, ring in self.rings.items():
            empty = tuple(np.zeros(1) for _ in range(ring.buf.shape[1]))
            self.handles[key] = gui.add_uplot(
                empty, _series(labels[key]), title=titles[key], aspect=2.0,
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                legend=uplot.Legend(show=True),
            )
        self.samples = 0
        self.sends = 0
        self._last_t = None
        self._last_send = -1e9

    def sample(self, snap: Snapshot) -> bool:
        """Push one row per ring from a snapshot with a new time; True when pushed."""
        t = snap.time
        if self._last_t is not None and t == self._last_t:
            return False
        if self._last_t is not None and t < self._last_t:  # reset: start over
            for r in self.rings.values():
                r.clear()
        self._last_t = t
        robots = {r.name: r for r in snap.robots}
        self.rings["error"].push([t] + [1e3 * robots[n].tracking_error_m if n in robots else np.nan
                                        for n in self.tools])
        masters = {m.name: m for m in snap.masters}
        self.rings["force"].push([t] + [masters[n].force_n if n in masters else np.nan for n in self.masters])
        cons = {c.id: c for c in snap.constraints}
        row = [t]
        for cid, _ in self.constraints:
            c = cons.get(cid)
            m = constraint_margin(c, self.zone.get(cid, "restricted")) if c else None
            row.append(np.nan if m is None else 1e3 * m)
        self.rings["distance"].push(row)
        self.samples += 1
        return True

    def follow(self, snap: Snapshot, timeline=None) -> None:
        """Sample a new instant; for a replay's ``timeline``, the first instant shown and one
        after a jump (a seek) refill the window from the recording instead."""
        last = self._last_t
        if timeline is not None:
            frame = 4.0 * max(1.0, timeline.speed) / self.capacity_hz  # s of session time between two frames
            if last is None or not 0.0 <= snap.time - last <= frame:
                self.refill(timeline.history(snap.time - WINDOW, snap.time, self.capacity_hz))
                return
        self.sample(snap)

    def refill(self, snapshots: list[Snapshot]) -> None:
        """Start over with these instants, oldest first (a replay's window after a seek)."""
        for r in self.rings.values():
            r.clear()
        self._last_t = None
        for snap in snapshots:
            self.sample(snap)
        self._last_send = -1e9  # re-send at the next frame

    def send(self, now: float, force: bool = False) -> bool:
        """Re-send the windows at most PLOT_HZ times a second."""
        if not force and now - self._last_send < 1.0 / PLOT_HZ:
            return False
        self._last_send = now
        for key, ring in self.rings.items():
            if ring.count == 0:
                continue
            cols = ring.columns()
            t = cols[0]
            keep = t >= t[-1] - WINDOW
            data = tuple(np.nan_to_num(c[keep], nan=0.0) if j else c[keep] for j, c in enumerate(cols))
            self.handles[key].data = data
        self.sends += 1
        return True

    def remove(self) -> None:
        for h in self.handles.values():
            h.remove()
        self.handles.clear()
