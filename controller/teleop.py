"""Master side: the master-to-slave mapping and Cartesian impedance, eq. (7).

Mapping (Sec. V, Table II "MS"; dVRK teleoperation, reference.md sec. 6):

    t_d = t_s0 + s R_reg (t_m - t_m0)          relative translation, scaled by s
    r_d = r_reg r_m r_off,  r_off = (r_reg r_m0)* r_s0     orientation with an offset

with (t_m0, r_m0) the master pose and (t_s0, r_s0) the slave's desired pose
captured at engage, r_reg the registration rotation from master to slave
coordinates. While the clutch is pressed the desired pose holds and the master
moves freely; on release the anchors are captured again so nothing jumps.

Impedance, eq. (7): Gamma = -eta_f t_tilde^master - eta_V t_dot_master, with
t_tilde^master = R_reg^T (t_d - t) / s the slave's tracking error seen from the
master: the master's offset from the pose that would match the slave. With this
sign a slave held back by a constraint pulls the operator's hand back toward it
(the paper's "feel any task-space directions in which the robot has difficulty
moving"); the paper's t_tilde = t - t_d is the same vector seen from the slave.
Units: eta_f in N/m, eta_V in N s/m, Gamma in N.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import jit
from .dq import Array, qmul, rotate
from .tasks import _qmul, conj4


@jit
def _rotate(r: Array, v: Array) -> Array:
    """vec3 of r v r* (unit r)."""
    w, x, y, z = r[0], r[1], r[2], r[3]
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    c0 = y * v[2] - z * v[1]
    c1 = z * v[0] - x * v[2]
    c2 = x * v[1] - y * v[0]
    out = np.empty(3)
    out[0] = v[0] + 2.0 * (w * c0 + y * c2 - z * c1)
    out[1] = v[1] + 2.0 * (w * c1 + z * c0 - x * c2)
    out[2] = v[2] + 2.0 * (w * c2 + x * c1 - y * c0)
    return out


@jit
def _follow(t_s0, s, r_reg, t_m, t_m0, r_m, r_off):
    """t_d = t_s0 + s R_reg (t_m - t_m0);  r_d = r_reg r_m r_off."""
    return t_s0 + s * _rotate(r_reg, t_m - t_m0), _qmul(_qmul(r_reg, r_m), r_off)


@jit
def _impedance(r_reg, s, t_d, t, t_dot_master, eta_f, eta_V):
    """Gamma = -eta_f R_reg^T (t_d - t) / s - eta_V t_dot_master."""
    rc = r_reg.copy()
    rc[1:] = -rc[1:]
    return -eta_f * _rotate(rc, t_d - t) / s - eta_V * t_dot_master


def normalize_quaternion(r: Array) -> Array:
    """r / ||r||; raises ValueError for a zero or non-finite quaternion."""
    r = np.asarray(r, dtype=float)
    n = float(np.linalg.norm(r))
    if r.shape != (4,) or not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"a rotation must be 4 finite numbers w, x, y, z with non-zero norm, got {r.tolist()!r}")
    return r / n


class MasterSlaveMapping:
    """Registration, motion scaling, orientation offset and clutch for one master-slave pair."""

    def __init__(self, motion_scale: float, r_reg: Array = (1.0, 0.0, 0.0, 0.0)):
        self.r_reg = normalize_quaternion(r_reg)
        self.clutched = False
        self._anchor: tuple[Array, Array, Array] | None = None
        self._held: tuple[Array, Array] | None = None
        self._master: tuple[Array, Array] | None = None
        self.set_motion_scale(motion_scale)

    def set_motion_scale(self, s: float) -> None:
        """Change s; when engaged, re-anchor at the last master pose so nothing jumps."""
        if not (np.isfinite(s) and s > 0.0):
            raise ValueError(f"motion_scale must be finite and > 0, got {s!r}")
        self.motion_scale = float(s)
        if self._anchor is not None and not self.clutched:
            self.engage(*self._master, *self._held)

    def engage(self, t_m: Array, r_m: Array, t_s: Array, r_s: Array) -> None:
        """Capture anchors: from now on the slave's desired pose follows the master."""
        t_m, r_m = np.asarray(t_m, float), normalize_quaternion(r_m)
        t_s, r_s = np.asarray(t_s, float), normalize_quaternion(r_s)
        r_off = qmul(conj4(qmul(self.r_reg, r_m)), r_s)
        self._anchor = (t_m.copy(), t_s.copy(), r_off)
        self._held = (t_s.copy(), r_s.copy())
        self._master = (t_m.copy(), r_m.copy())

    def set_clutch(self, pressed: bool, t_m: Array, r_m: Array) -> None:
        """Press: hold the desired pose. Release: re-anchor at the current master pose."""
        if pressed == self.clutched:
            return
        self.clutched = pressed
        if not pressed and self._held is not None:
            self.engage(t_m, r_m, *self._held)

    def desired(self, t_m: Array, r_m: Array) -> tuple[Array, Array]:
        """Desired slave pose (t_d, r_d) for the master pose (t_m, r_m); r_m must be unit
        (``normalize_quaternion`` it first when it comes from outside)."""
        if self._anchor is None:
            raise RuntimeError("mapping not engaged: call engage() with the starting poses first")
        self._master = (t_m, r_m)
        if self.clutched:
            return self._held
        t_m0, t_s0, r_off = self._anchor
        self._held = _follow(t_s0, self.motion_scale, self.r_reg, np.asarray(t_m, dtype=float), t_m0,
                             np.asarray(r_m, dtype=float), r_off)
        return self._held

    def state(self) -> dict:
        """The mapping's state as plain lists (for checkpoints)."""
        lst = lambda xs: None if xs is None else [list(map(float, x)) for x in xs]  # noqa: E731
        return {"clutched": self.clutched, "motion_scale": self.motion_scale, "r_reg": self.r_reg.tolist(),
                "anchor": lst(self._anchor), "held": lst(self._held), "master": lst(self._master)}

    def set_state(self, st: dict) -> None:
        arr = lambda xs: None if xs is None else tuple(np.array(x) for x in xs)  # noqa: E731
        self.clutched, self.motion_scale = st["clutched"], st["motion_scale"]
        self.r_reg = np.array(st["r_reg"])
        self._anchor, self._held, self._master = arr(st["anchor"]), arr(st["held"]), arr(st["master"])

    def to_master(self, v_slave: Array) -> Array:
        """A slave-side translation seen from the master: R_reg^T v / s."""
        return rotate(conj4(self.r_reg), v_slave) / self.motion_scale


class CartesianImpedance(NamedTuple):
    """eq. (7): stiffness eta_f (N/m) and viscosity eta_V (N s/m)."""

    eta_f: float
    eta_V: float

    def master_force(self, mapping: MasterSlaveMapping, t: Array, t_d: Array, t_dot_master: Array) -> Array:
        """Gamma for slave tip t and desired t_d (m, slave frame), master velocity (m/s)."""
        return _impedance(mapping.r_reg, mapping.motion_scale, np.asarray(t_d, dtype=float),
                          np.asarray(t, dtype=float), np.asarray(t_dot_master, dtype=float),
                          float(self.eta_f), float(self.eta_V))
