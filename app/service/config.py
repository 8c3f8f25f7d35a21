"""Session configurations: parameter overrides, constraint toggles and master poses.

A configuration is ``{"scene": id, "overrides": {...}}``. Overrides name any of the
controller parameters of Problem (6) and eq. (7) (alpha, beta, eta, eta_d, motion_scale,
eta_f, eta_V, solver), constraint toggles ``{"constraints": {id: bool}}``, constraint geometry
``{"geometry": {id: {key: value}}}`` (a kind's live keys: ``kinds``) and master poses
``{"masters": {name: {"position", "wxyz"}}}``.

Parameters, toggles and geometry are folded into a copy of the scene (so that a reset, from
the API or from the console, returns to the configured start); master poses are applied to
the new session after its reset (``commands.reset``). Demo links carry the same configuration
in a query string (``/demo/dvrk_peg_transfer?beta=0.99&geometry.floor.point=0,0,0.01``).
"""

from __future__ import annotations

import math
from typing import Annotated, Any
from urllib.parse import urlencode

from pydantic import BaseModel, ConfigDict, Field, StrictBool, ValidationError

from controller.solvers import available_solvers

from ..sim.commands import PARAM_NAMES, PARAM_RANGES, check_param, constraint_geometry
from ..sim.errors import InputError
from ..sim.scene import Scene, parse_scene
from ..sim.snapshot import Snapshot

FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
Quat = Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]

CONTROLLER_KEYS = ("alpha", "beta", "eta", "eta_d", "solver")
IMPEDANCE_KEYS = ("eta_f", "eta_V")


def param_allowed(key: str) -> str:
    """What a parameter accepts, in words (from the session's own ranges)."""
    if key == "solver":
        return ", ".join(available_solvers())
    if key in PARAM_RANGES:
        return PARAM_RANGES[key][2]
    return ""


class MasterPose(BaseModel):
    """A master handle pose: position (m) and rotation as a quaternion [w, x, y, z]
    (normalised if it is not unit; it must not be zero)."""

    model_config = ConfigDict(extra="forbid")
    position: Vec3
    wxyz: Quat = [1.0, 0.0, 0.0, 0.0]


class Params(BaseModel):
    """Controller parameters, any subset: alpha, beta in [0, 1]; eta, eta_d in 1/s;
    motion_scale (slave / master); eta_f (N/m), eta_V (N s/m); the QP solver."""

    model_config = ConfigDict(extra="forbid")
    alpha: FiniteFloat | None = Field(None, description=param_allowed("alpha"))
    beta: FiniteFloat | None = Field(None, description=param_allowed("beta"))
    eta: FiniteFloat | None = Field(None, description=param_allowed("eta"))
    eta_d: FiniteFloat | None = Field(None, description=param_allowed("eta_d"))
    motion_scale: FiniteFloat | None = Field(None, description=param_allowed("motion_scale"))
    eta_f: FiniteFloat | None = Field(None, description=param_allowed("eta_f"))
    eta_V: FiniteFloat | None = Field(None, description=param_allowed("eta_V"))
    solver: str | None = Field(None, description="one of the installed QP solvers")

    def given(self) -> dict[str, Any]:
        return {k: v for k, v in self.model_dump().items() if v is not None}


class Overrides(Params):
    """Parameters plus constraint toggles and master poses for a new session."""

    constraints: dict[str, StrictBool] = Field(default_factory=dict, description="constraint id -> enabled")
    geometry: dict[str, dict[str, FiniteFloat | list[FiniteFloat]]] = Field(
        default_factory=dict, description="constraint id -> live values (d_safe, point, normal, center, radius, "
        "half_extents, wxyz: what the constraint's kind allows), m")
    masters: dict[str, MasterPose] = Field(default_factory=dict, description="master name -> pose")

    def normalized(self) -> dict[str, Any]:
        out: dict[str, Any] = self.given()
        for key in ("constraints", "geometry", "masters"):
            out.pop(key, None)
        if self.constraints:
            out["constraints"] = dict(self.constraints)
        if self.geometry:
            out["geometry"] = {cid: dict(v) for cid, v in self.geometry.items()}
        if self.masters:
            out["masters"] = {k: v.model_dump() for k, v in self.masters.items()}
        return out


def check_overrides(scene: Scene, overrides: dict[str, Any]) -> dict[str, Any]:
    """Validate normalised overrides against ``scene``; return them unchanged or raise InputError."""
    for key, value in overrides.items():
        if key in PARAM_NAMES or key == "solver":
            check_param(key, value, scene.controller.dt)
        elif key == "constraints":
            known = [c.id for c in scene.constraints]
            for cid, enabled in value.items():
                if cid not in known:
                    raise InputError(f"constraints.{cid}: unknown constraint; allowed: {', '.join(known)}")
                if not isinstance(enabled, bool):
                    raise InputError(f"constraints.{cid}: expected true or false, got {enabled!r}")
        elif key == "geometry":
            for cid, values in value.items():
                constraint_geometry(scene, cid, values)
        elif key == "masters":
            known = [m.name for m in scene.masters]
            for name, pose in value.items():
                if name not in known:
                    raise InputError(f"masters.{name}: unknown master; allowed: {', '.join(known) or '(none)'}")
                if math.sqrt(sum(x * x for x in pose["wxyz"])) < 1e-12:
                    raise InputError(f"masters.{name}.wxyz: a rotation [w, x, y, z] must have a non-zero norm")
        else:
            allowed = ", ".join((*PARAM_NAMES, "solver", "constraints", "geometry", "masters"))
            raise InputError(f"{key}: unknown override; allowed: {allowed}")
    return overrides


def scene_with_overrides(scene: Scene, overrides: dict[str, Any]) -> Scene:
    """A copy of ``scene`` with the parameter overrides and constraint toggles folded in."""
    keys = set(overrides) - {"masters"}
    if not keys:
        return scene
    d = scene.model_dump()
    for key in CONTROLLER_KEYS:
        if key in overrides:
            d["controller"][key] = overrides[key]
    for key in IMPEDANCE_KEYS:
        if key in overrides:
            d["impedance"][key] = overrides[key]
    if "motion_scale" in overrides:
        for m in d["masters"]:
            m["motion_scale"] = overrides["motion_scale"]
    for c in d["constraints"]:
        if c["id"] in overrides.get("constraints", {}):
            c["enabled"] = overrides["constraints"][c["id"]]
    specs = {c.id: c for c in scene.constraints}
    for i, c in enumerate(d["constraints"]):
        if c["id"] in overrides.get("geometry", {}):
            d["constraints"][i] = {**c, **specs[c["id"]].edited(scene.world, overrides["geometry"][c["id"]]).model_dump(
                include=set(specs[c["id"]].LIVE.values()))}
    return parse_scene(d, f"{scene.id} with overrides")


def parse_overrides(raw: dict[str, Any]) -> dict[str, Any]:
    """Type-check an overrides mapping (as sent to the API); raise InputError naming the field."""
    try:
        return Overrides.model_validate(raw).normalized()
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise InputError(f"{loc}: {err['msg']}") from None


# ------------------------------------------------------------------ query strings
def _bool(text: str, field: str) -> bool:
    low = text.strip().lower()
    if low in ("1", "true", "on", "yes"):
        return True
    if low in ("0", "false", "off", "no"):
        return False
    raise InputError(f"{field}: expected on/off (true/false, 1/0), got {text!r}")


def _numbers(text: str, field: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise InputError(f"{field}: expected comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{field}: every value must be finite (no NaN or infinity), got {text!r}")
    return values


QUERY_HELP = ("alpha, beta, eta, eta_d, motion_scale, eta_f, eta_V (numbers), solver, "
              "disable=ID[,ID], enable=ID[,ID], constraint.ID=on|off, "
              "geometry.ID.KEY=v[,v,...] (KEY: d_safe, point, normal, center, radius, half_extents, wxyz), "
              "master.NAME=x,y,z[,w,x,y,z]")


def overrides_from_query(items: list[tuple[str, str]]) -> dict[str, Any]:
    """Overrides from a demo link's query string (see QUERY_HELP); raise InputError."""
    raw: dict[str, Any] = {}
    constraints: dict[str, bool] = {}
    geometry: dict[str, dict[str, Any]] = {}
    masters: dict[str, dict] = {}
    for key, value in items:
        if key in PARAM_NAMES:
            try:
                v = float(value)
            except ValueError:
                raise InputError(f"{key}: expected a number, got {value!r}") from None
            if not math.isfinite(v):
                raise InputError(f"{key}: expected a finite number (no NaN or infinity), got {value!r}")
            raw[key] = v
        elif key == "solver":
            raw[key] = value
        elif key in ("disable", "enable"):
            for cid in filter(None, (s.strip() for s in value.split(","))):
                constraints[cid] = key == "enable"
        elif key.startswith("constraint."):
            constraints[key.removeprefix("constraint.")] = _bool(value, key)
        elif key.startswith("geometry.") and key.count(".") == 2:
            _, cid, name = key.split(".")
            nums = _numbers(value, key)
            geometry.setdefault(cid, {})[name] = nums[0] if len(nums) == 1 else nums
        elif key.startswith("master."):
            nums = _numbers(value, key)
            if len(nums) not in (3, 7):
                raise InputError(f"{key}: expected x,y,z or x,y,z,w,qx,qy,qz (3 or 7 numbers), got {len(nums)}")
            masters[key.removeprefix("master.")] = {
                "position": nums[:3], "wxyz": nums[3:] if len(nums) == 7 else [1.0, 0.0, 0.0, 0.0]}
        elif key in ("token",):
            continue
        else:
            raise InputError(f"{key}: unknown demo-link option; allowed: {QUERY_HELP}")
    if constraints:
        raw["constraints"] = constraints
    if geometry:
        raw["geometry"] = geometry
    if masters:
        raw["masters"] = masters
    return parse_overrides(raw)


def overrides_to_query(overrides: dict[str, Any]) -> str:
    """The query string of a demo link carrying ``overrides`` (inverse of overrides_from_query)."""
    items: list[tuple[str, str]] = []
    for key in (*PARAM_NAMES, "solver"):
        if key in overrides:
            items.append((key, repr(overrides[key]) if isinstance(overrides[key], float) else str(overrides[key])))
    cons = overrides.get("constraints", {})
    off = [c for c, e in cons.items() if not e]
    on = [c for c, e in cons.items() if e]
    if off:
        items.append(("disable", ",".join(off)))
    if on:
        items.append(("enable", ",".join(on)))
    for cid, values in overrides.get("geometry", {}).items():
        for name, v in values.items():
            items.append((f"geometry.{cid}.{name}",
                          ",".join(repr(float(x)) for x in (v if isinstance(v, list) else [v]))))
    for name, pose in overrides.get("masters", {}).items():
        items.append((f"master.{name}", ",".join(repr(float(x)) for x in (*pose["position"], *pose["wxyz"]))))
    return urlencode(items, safe=",")


# ------------------------------------------------------------------ current configuration
def current_overrides(base: Scene, snap: Snapshot) -> dict[str, Any]:
    """What differs in a session's state from the scene file ``base``."""
    out: dict[str, Any] = {}
    c, imp, p = base.controller, base.impedance, snap.params
    for key, default in (("alpha", c.alpha), ("beta", c.beta), ("eta", c.eta), ("eta_d", c.eta_d),
                         ("eta_f", imp.eta_f), ("eta_V", imp.eta_V)):
        if getattr(p, key) != default:
            out[key] = float(getattr(p, key))
    if snap.solver.name != c.solver:
        out["solver"] = snap.solver.name
    scales = {m.name: m.motion_scale for m in snap.masters}
    defaults = {m.name: m.motion_scale for m in base.masters}
    if scales and len(set(scales.values())) == 1 and any(scales[n] != defaults.get(n) for n in scales):
        out["motion_scale"] = float(next(iter(scales.values())))
    enabled = {cs.id: cs.enabled for cs in base.constraints}
    toggles = {x.id: x.enabled for x in snap.constraints if x.id in enabled and x.enabled != enabled[x.id]}
    if toggles:
        out["constraints"] = toggles
    specs = {cs.id: cs for cs in base.constraints}
    geometry = {}
    for x in snap.constraints:
        start = specs[x.id].geometry(base.world) if x.id in specs else {}
        moved = {k: v for k, v in x.geometry.items() if k in start and v != start[k]}
        if moved:
            geometry[x.id] = moved
    if geometry:
        out["geometry"] = geometry
    return out
