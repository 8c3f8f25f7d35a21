"""Commands to a session: every input as a value, checked against the scene before it is applied.

A command is built by one of the functions below, which validate the raw input against the
scene alone (names, ranges, finite numbers) and raise ``InputError`` naming the field and what
is allowed; a built command is always applicable. So a caller in another thread or process
learns of bad input at once, and the control loop applies commands between two periods
without failing. Commands are plain data: a recording logs them (``to_json``) and a replay
applies them again (``from_json``), bit for bit.

``methods.CommandMethods`` gives the Session and the control loops a named method per command;
``scripted`` adds the CRTK commands of scripted robots (registered here, ``register``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from controller.solvers import available_solvers

from .errors import InputError

MAX_STEPS_PER_CALL = 20_000  # 20 s of simulated time at dt = 1 ms in one request

PARAM_RANGES = {
    "alpha": (0.0, 1.0, "in [0, 1]"),
    "beta": (0.0, 1.0, "in [0, 1]"),
    "eta": (1e-9, 1e4, "in (0, 10000] 1/s"),
    "eta_d": (1e-9, None, "> 0 1/s with eta_d * dt < 1"),
    "motion_scale": (1e-3, 10.0, "in [0.001, 10]"),
    "eta_f": (0.0, 1e4, "in [0, 10000] N/m"),
    "eta_V": (0.0, 1e3, "in [0, 1000] N s/m"),
}
"""Parameter -> (lowest, highest or None, what is allowed in words)."""
PARAM_NAMES = tuple(PARAM_RANGES)


class Command:
    op: ClassVar[str]

    def to_json(self) -> dict:
        return {"op": self.op, **asdict(self)}


@dataclass(frozen=True)
class SetMasterPose(Command):
    """A master handle's pose: position (m) and unit quaternion wxyz; ``t``, the input's own
    time stamp (s, the sender's clock), is echoed in the period rows for round-trip timing.
    A device reports its gripper and clutch pedal with the pose: ``jaw`` (the jaw command,
    as ``SetJaw``) and ``clutch`` (as ``SetClutch``), None when the sample has none."""

    name: str
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    t: float | None = None
    jaw: float | None = None
    clutch: bool | None = None
    op: ClassVar[str] = "pose"


@dataclass(frozen=True)
class SetClutch(Command):
    """Press (True: the tool holds still) or release (False: follow again, re-anchored) a clutch."""

    name: str
    engaged: bool
    op: ClassVar[str] = "clutch"


@dataclass(frozen=True)
class SetJaw(Command):
    """The jaw command of a master: the opening its robot's jaw moves to (rad; m for a
    prismatic gripper joint), within the jaw joint's limits, at the scene's ``jaw_rate``."""

    name: str
    angle: float
    op: ClassVar[str] = "jaw"


@dataclass(frozen=True)
class SetOperatorPresent(Command):
    """The operator is present (True) or away (False: no master drives its robot)."""

    present: bool
    op: ClassVar[str] = "operator"


@dataclass(frozen=True)
class SetLocks(Command):
    """Lock (True) or unlock (False) a master's translation and rotation; None: unchanged."""

    name: str
    translation: bool | None = None
    rotation: bool | None = None
    op: ClassVar[str] = "lock"


@dataclass(frozen=True)
class SetAlignment(Command):
    """A master's orientation alignment, ``"offset"`` or ``"absolute"``, and the tolerance (rad)
    an absolute alignment needs; None: unchanged."""

    name: str
    mode: str | None = None
    tolerance: float | None = None
    op: ClassVar[str] = "alignment"


@dataclass(frozen=True)
class SetRegistration(Command):
    """The frame a master's motion is expressed in: ``"world"`` or ``"camera"``."""

    name: str
    frame: str
    op: ClassVar[str] = "registration"


@dataclass(frozen=True)
class SetParams(Command):
    """Any of PARAM_NAMES and ``solver``, applied all together."""

    values: dict[str, Any]
    op: ClassVar[str] = "params"


@dataclass(frozen=True)
class SetConstraintEnabled(Command):
    id: str
    enabled: bool
    op: ClassVar[str] = "constraint"


@dataclass(frozen=True)
class SetConstraintGeometry(Command):
    """New live values of one constraint (``kinds``: a kind's ``LIVE`` keys: d_safe, a plane's
    point and normal, a sphere's center and radius, a box's center, half_extents and wxyz)."""

    id: str
    values: dict[str, Any]
    op: ClassVar[str] = "geometry"


@dataclass(frozen=True)
class Reset(Command):
    """Back to the scene's start; then the masters named here at these poses (name -> pose)."""

    masters: dict[str, SetMasterPose] = field(default_factory=dict)
    op: ClassVar[str] = "reset"

    def to_json(self) -> dict:
        return {"op": self.op, "masters": {n: p.to_json() for n, p in self.masters.items()}}


@dataclass(frozen=True)
class Step(Command):
    """Advance n control periods at once (sessions that are stepped, not run in real time)."""

    n: int
    op: ClassVar[str] = "step"


_BY_OP = {c.op: c for c in (SetMasterPose, SetClutch, SetParams, SetConstraintEnabled, SetConstraintGeometry, Reset,
                            Step, SetJaw, SetOperatorPresent, SetLocks, SetAlignment, SetRegistration)}


def register(cls: type) -> type:
    """Make a command class of another module (``scripted``) known to ``from_json``."""
    _BY_OP[cls.op] = cls
    return cls


def from_json(d: dict) -> Command:
    """The command of ``Command.to_json`` (from a recording of this project: trusted, exact)."""
    d = dict(d)
    cls = _BY_OP[d.pop("op")]
    if cls.__module__ != __name__:  # registered: lists were tuples
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
    if cls is Reset:
        return Reset({n: from_json(p) for n, p in d.get("masters", {}).items()})
    if cls is SetMasterPose:
        return SetMasterPose(d["name"], tuple(d["position"]), tuple(d["wxyz"]), d.get("t"), d.get("jaw"),
                             d.get("clutch"))
    return cls(**d)


# ---------------------------------------------------------------------- building, checked
def vector(value: Any, n: int, field: str) -> np.ndarray:
    """n finite numbers, or InputError naming ``field``."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{field}: expected {n} numbers, got {value!r}") from None
    if a.shape != (n,):
        raise InputError(f"{field}: expected {n} numbers, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{field}: every value must be finite (no NaN or infinity), got {a.tolist()}")
    return a


def numbers(value: Any, n: int, field: str) -> tuple[float, ...]:
    """``vector`` as a tuple; the common input (a list of n finite plain numbers, e.g. a device's
    1 kHz samples) without numpy."""
    if type(value) in (list, tuple) and len(value) == n and all(type(x) in (int, float) for x in value):
        try:
            out = tuple(map(float, value))
        except OverflowError:
            out = ()
        if out and all(map(math.isfinite, out)):
            return out
    return tuple(vector(value, n, field).tolist())


def _known(names: list[str], name: str, what: str) -> None:
    if name not in names:
        raise InputError(f"unknown {what} {name!r}; {what}s: {', '.join(names) or '(none)'}")


def _number(value: Any, field: str) -> float:
    """A finite number (not a boolean; an integer too large for a float is not finite)."""
    if not isinstance(value, bool) and isinstance(value, (int, float)):
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if math.isfinite(x):
            return x
    raise InputError(f"{field}: expected a finite number, got {value!r}")


def _master(scene, name: str) -> None:
    _known([m.name for m in scene.masters], name, "master")


def _bool(value: Any, field: str) -> bool:
    if not isinstance(value, bool):
        raise InputError(f"{field}: expected true or false, got {value!r}")
    return value


def within_workspace(scene, p, field: str = "position"):
    """``p`` (m, 3 finite numbers) if it is within the scene's workspace bound
    (``world.workspace_radius`` from the world origin), else InputError naming the bound."""
    bound = scene.world.workspace_radius
    dist = math.hypot(*p)  # scaled inside: no overflow near 1e308
    if not dist <= bound:
        raise InputError(f"{field}: {dist:.6g} m from the world origin is outside the workspace bound of "
                         f"{bound:g} m (world.workspace_radius of scene {scene.id!r}); "
                         f"allowed: a point within {bound:g} m of the world origin")
    return p


def master_pose(scene, name: str, position: Any, wxyz: Any, t: Any = None) -> SetMasterPose:
    """A master pose within the workspace bound; a non-unit quaternion is normalised (it must
    not be zero); ``t`` an optional finite time stamp of the input (s)."""
    _master(scene, name)
    p = within_workspace(scene, numbers(position, 3, "position"))
    r = numbers(wxyz, 4, "wxyz")
    norm = math.hypot(*r)
    if not norm >= 1e-9:
        raise InputError(f"wxyz: a rotation [w, x, y, z] must have a non-zero norm, got {list(r)}")
    stamp = None if t is None else (t if type(t) is float and math.isfinite(t) else float(vector(t, 1, "t")[0]))
    return SetMasterPose(name, p, tuple(x / norm for x in r), stamp)


def clutch(scene, name: str, engaged: Any) -> SetClutch:
    _master(scene, name)
    return SetClutch(name, _bool(engaged, "engaged"))


def jaw_angle(rig, name: str, angle: Any, field: str = "angle") -> float:
    """``angle`` if it is a finite number within the jaw joint's limits of the robot master
    ``name`` drives, else InputError naming ``field`` and the range."""
    scene = rig.scene
    _master(scene, name)
    i = scene.robot_index(next(m.robot for m in scene.masters if m.name == name))
    a = _number(angle, field)
    rng = rig.jaw_range(i)
    if rng is None:
        raise InputError(f"{field}: robot {scene.robots[i].name!r} of master {name!r} has no jaw (no display "
                         "joint); allowed: none")
    lo, hi = rng
    if not lo <= a <= hi:
        raise InputError(f"{field}: {a:g} is outside the jaw's range of robot {scene.robots[i].name!r} "
                         f"(joint {rig.jaw_joint(i)!r}); allowed: a number in [{lo:g}, {hi:g}] rad")
    return a


def jaw(rig, name: str, angle: Any) -> SetJaw:
    return SetJaw(name, jaw_angle(rig, name, angle))


def device_sample(rig, name: str, position: Any, wxyz: Any, t: Any, jaw: Any = None,
                  clutch: Any = None) -> SetMasterPose:
    """One sample of an input device: the master pose (``master_pose``, with its time stamp
    ``t``), and optionally the jaw command and the clutch pedal, all checked."""
    c = master_pose(rig.scene, name, position, wxyz, t)
    j = None if jaw is None else jaw_angle(rig, name, jaw, "jaw")
    k = None if clutch is None else _bool(clutch, "clutch")
    return SetMasterPose(c.name, c.position, c.wxyz, c.t, j, k)


def operator_present(present: Any) -> SetOperatorPresent:
    return SetOperatorPresent(_bool(present, "present"))


def locks(scene, name: str, translation: Any = None, rotation: Any = None) -> SetLocks:
    _master(scene, name)
    if translation is None and rotation is None:
        raise InputError("lock: give translation or rotation (true: lock, false: unlock); "
                         "allowed: translation, rotation")
    return SetLocks(name, None if translation is None else _bool(translation, "translation"),
                    None if rotation is None else _bool(rotation, "rotation"))


ALIGNMENT_MODES = ("offset", "absolute")


def alignment(scene, name: str, mode: Any = None, tolerance: Any = None) -> SetAlignment:
    """Alignment ``mode`` (offset, absolute) and ``tolerance`` (rad, in (0, pi]); at least one."""
    _master(scene, name)
    if mode is None and tolerance is None:
        raise InputError("alignment: give mode or tolerance; allowed: mode, tolerance")
    if mode is not None and mode not in ALIGNMENT_MODES:
        raise InputError(f"mode: unknown alignment {mode!r}; allowed: {', '.join(ALIGNMENT_MODES)}")
    tol = None if tolerance is None else _number(tolerance, "tolerance")
    if tol is not None and not 0.0 < tol <= math.pi:
        raise InputError(f"tolerance: must be in (0, pi] rad, got {tol!r}")
    return SetAlignment(name, mode, tol)


def registration(scene, name: str, frame: Any) -> SetRegistration:
    """``frame``: world, or camera when the scene declares one."""
    _master(scene, name)
    frames = ["world"] + (["camera"] if scene.camera is not None else [])
    if frame not in frames:
        why = " (the scene declares no camera)" if frame == "camera" else ""
        raise InputError(f"frame: {frame!r} is not a registration frame of scene {scene.id!r}{why}; "
                         f"allowed: {', '.join(frames)}")
    return SetRegistration(name, frame)


def check_param(key: str, value: Any, dt: float) -> Any:
    """``value`` if it is allowed for parameter ``key`` (a float, or a solver name), else InputError."""
    if key == "solver":
        if value not in available_solvers():
            raise InputError(f"solver: unknown {value!r}; allowed: {', '.join(available_solvers())}")
        return value
    value = _number(value, key)
    lo, hi, text = PARAM_RANGES[key]
    if value < lo or (hi is not None and value > hi) or (key == "eta_d" and value * dt >= 1.0):
        raise InputError(f"{key}: must be {text}, got {value!r}")
    return value


def params(scene, values: dict[str, Any]) -> SetParams:
    """Any of beta, alpha, eta, eta_d, motion_scale, eta_f, eta_V, solver: all valid, or InputError."""
    allowed = set(PARAM_RANGES) | {"solver"}
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise InputError(f"unknown parameter(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    return SetParams({k: check_param(k, v, scene.controller.dt) for k, v in values.items()})


def constraint_enabled(scene, cid: str, enabled: Any) -> SetConstraintEnabled:
    ids = [c.id for c in scene.constraints]
    if cid not in ids:
        raise InputError(f"unknown constraint {cid!r}; constraints: {', '.join(ids)}")
    return SetConstraintEnabled(cid, _bool(enabled, "enabled"))


def constraint_geometry(scene, cid: str, values: dict[str, Any]) -> SetConstraintGeometry:
    """New live values for constraint ``cid``, validated as the scene file is (InputError
    ``key: problem``; nothing is applied). Numbers are kept as given (SI units)."""
    specs = {c.id: c for c in scene.constraints}
    if cid not in specs:
        raise InputError(f"unknown constraint {cid!r}; constraints: {', '.join(specs)}")
    if not isinstance(values, dict) or not values:
        raise InputError(f"geometry: give at least one of {', '.join(specs[cid].LIVE) or '(none for this kind)'}")
    try:
        specs[cid].edited(scene.world, values)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    plain = {k: ([float(x) for x in v] if isinstance(v, (list, tuple)) else float(v)) for k, v in values.items()}
    return SetConstraintGeometry(cid, plain)


def reset(scene, masters: dict[str, dict] | None = None) -> Reset:
    """A reset, then each master of ``masters`` (name -> {"position", "wxyz"}) at that pose."""
    return Reset({n: master_pose(scene, n, p["position"], p.get("wxyz", (1.0, 0.0, 0.0, 0.0)))
                  for n, p in (masters or {}).items()})


def advance(n: Any) -> Step:
    """The command that advances the session ``n`` control periods (``Session.step``)."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_STEPS_PER_CALL:
        raise InputError(f"steps: expected a whole number in [1, {MAX_STEPS_PER_CALL}], got {n!r}")
    return Step(n)
