"""Session recordings: a checkpoint of the state, then every input, replayed bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from controller import CartesianImpedance, Target

from .session import Session


def checkpoint(session: Session) -> dict:
    """Everything ``Session.step`` depends on, as JSON-exact data (floats round-trip through repr)."""
    qp = session.qp
    return {
        "t": session.t, "steps": session.steps, "failed_solves": session.failed_solves,
        "q": [q.tolist() for q in session.q],
        "targets": [[list(map(float, tg.t_d)), list(map(float, tg.r_d))] for tg in session.targets],
        "params": {k: getattr(session.params, k) for k in ("alpha", "beta", "eta", "eta_d")},
        "impedance": [session.impedance.eta_f, session.impedance.eta_V],
        "solver": qp.solver, "enabled": dict(session._enabled),
        "prediction": qp.prediction_state(),
        "masters": {
            n: {"position": m.position.tolist(), "wxyz": m.wxyz.tolist(), "velocity": m.velocity.tolist(),
                "prev_position": m.prev_position.tolist(), "force": m.force.tolist(),
                "mapping": m.mapping.state()}
            for n, m in session.masters.items()
        },
    }

def restore(session: Session, st: dict) -> None:
    """Put a session built from the same scene into the state of ``checkpoint``."""
    session.t, session.steps, session.failed_solves = st["t"], st["steps"], st["failed_solves"]
    session.q = [np.array(q) for q in st["q"]]
    session.kins = [r.kinematics(q) for r, q in zip(session.robots, session.q)]
    session.targets = [Target(np.array(a), np.array(b)) for a, b in st["targets"]]
    for k, v in st["params"].items():
        setattr(session.params, k, v)
    session.impedance = CartesianImpedance(*st["impedance"])
    if st["solver"] != session.qp.solver:
        session.qp.set_solver(st["solver"])
    for cid, on in st["enabled"].items():
        session.set_constraint_enabled(cid, on)
    session.qp.set_prediction_state(st["prediction"])
    for n, ms in st["masters"].items():
        m = session.masters[n]
        m.position, m.wxyz = np.array(ms["position"]), np.array(ms["wxyz"])
        m.velocity, m.prev_position = np.array(ms["velocity"]), np.array(ms["prev_position"])
        m.force = np.array(ms["force"])
        m.mapping.set_state(ms["mapping"])


def replay(path: str | Path) -> Session:
    """A fresh session at the recording's checkpoint with its inputs applied in order."""
    from .scene import parse_scene

    data = json.loads(Path(path).read_text())
    s = Session(parse_scene(data["scene"], str(path)))
    restore(s, data["start"])
    for ev in data["events"]:
        op = ev["op"]
        if op == "reset":
            s.reset()
        elif op == "pose":
            s.set_master_pose(ev["name"], ev["position"], ev["wxyz"])
        elif op == "clutch":
            s.set_clutch(ev["name"], ev["engaged"])
        elif op == "params":
            s.set_params(**ev["values"])
        elif op == "constraint":
            s.set_constraint_enabled(ev["id"], ev["enabled"])
        elif op == "step":
            s.step(ev["n"])
    return s
