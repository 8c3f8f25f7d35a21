"""One control period's state as a flat row of floats, for whoever needs every period.

Snapshots (``snapshot``) are for people and the API, at 30-60 Hz. A device that feeds the
force of eq. (7) back to a hand, and a recording of every control period, need the state of
each period instead, at 1 kHz and cheaply: ``PeriodLayout`` fixes where each value of a scene
sits in a row, ``Session.period_row`` fills one row after each step, and ``fields`` reads
them back by name (views into the row, or into a block of rows).

Row: time, steps, solver (ok, solve time, failed solves, index into ``available_solvers``),
parameters, operator present, commands (how many commands the control loop had applied by this
period: ``Session.commands``, counted by the runtime's journal); per robot q, q_dot, tip pose,
desired pose, CRTK operating state (index into ``scripted.OPERATING_STATES``), busy, homed, driven
by commands (1) or its master (0); per master pose,
force, clutch and the stamp of the last pose input (its ``t``, NaN when none came with one),
teleoperation state (index into ``FOLLOW_STATES``), jaw command and jaw (NaN without a jaw),
pose inputs applied so far; per constraint enabled, distance, safe distance, violation (NaN
distance when not measured) and active (1 when one of its rows binds the step's solution).
SI units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GLOBAL_FIELDS = (("time", 1), ("steps", 1), ("ok", 1), ("solve_time", 1), ("failed_solves", 1), ("solver", 1),
                 ("alpha", 1), ("beta", 1), ("eta", 1), ("eta_d", 1), ("eta_f", 1), ("eta_V", 1),
                 ("operator_present", 1), ("commands", 1))
ROBOT_FIELDS = (("q", "n"), ("q_dot", "n"), ("tip_position", 3), ("tip_wxyz", 4), ("desired_position", 3),
                ("desired_wxyz", 4), ("operating_state", 1), ("busy", 1), ("homed", 1), ("commanded", 1))
MASTER_FIELDS = (("position", 3), ("wxyz", 4), ("force", 3), ("clutch", 1), ("stamp", 1), ("state", 1),
                 ("jaw_command", 1), ("jaw", 1), ("poses", 1))
CONSTRAINT_FIELDS = (("enabled", 1), ("distance", 1), ("safe_distance", 1), ("violation", 1), ("active", 1))


@dataclass(frozen=True)
class PeriodLayout:
    """Where every value of a scene's period row sits: name -> slice. Names are ``time``,
    ``robot/<name>/q``, ``master/<name>/force``, ``constraint/<id>/distance``, ... (see the
    module docstring)."""

    slices: dict[str, slice]
    size: int
    robots: tuple[str, ...]
    masters: tuple[str, ...]
    constraints: tuple[str, ...]

    @classmethod
    def of(cls, robots: list[tuple[str, int]], masters: list[str], constraints: list[str]) -> PeriodLayout:
        """The layout for robots (name, joints), masters and constraint ids, in that order."""
        slices: dict[str, slice] = {}
        o = 0

        def add(name: str, k: int) -> None:
            nonlocal o
            slices[name] = slice(o, o + k)
            o += k

        for name, k in GLOBAL_FIELDS:
            add(name, k)
        for r, n in robots:
            for name, k in ROBOT_FIELDS:
                add(f"robot/{r}/{name}", n if k == "n" else k)
        for m in masters:
            for name, k in MASTER_FIELDS:
                add(f"master/{m}/{name}", k)
        for c in constraints:
            for name, k in CONSTRAINT_FIELDS:
                add(f"constraint/{c}/{name}", k)
        return cls(slices, o, tuple(r for r, _ in robots), tuple(masters), tuple(constraints))

    @classmethod
    def for_scene(cls, scene, robots) -> PeriodLayout:
        """The layout of a scene's rows (``robots``: its Robot objects, in scene order)."""
        return cls.of([(r.name, r.n) for r in robots], [m.name for m in scene.masters],
                      [c.id for c in scene.constraints])

    def field(self, rows: np.ndarray, name: str) -> np.ndarray:
        """The values of ``name`` in a row (k,) or a block of rows (m, k): a view."""
        return rows[..., self.slices[name]]

    def scalar(self, row: np.ndarray, name: str) -> float:
        return float(row[self.slices[name].start])
