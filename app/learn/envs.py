"""Gymnasium environments on the scenes: a policy moves the tools' desired poses, Problem (6)
keeps them out of the constraints.

``TeleopEnv`` is one scene's ``Session`` behind the Gymnasium API. Each ``step(action)`` is
one action period (``action_rate``, default 20 Hz): the action moves each driven robot's
desired tool pose by a bounded step, and the session then runs that many control periods
(50 at dt = 1 ms) of Problem (6) toward it. The QP is the safety layer: whatever the policy
asks, the tool stops at the vector field inequalities. ``safe=False`` is the unsafe baseline:
the same env with every VFI of the scene switched off (joint limits stay: they are the
robot's own).

Action (``Box(-1, 1)``, float32), per driven robot in order: a translation step (3, times
``max_step`` m), with ``rotation=True`` a rotation step (3, a rotation vector in the world
frame, times ``max_rotation`` rad), with ``jaw=True`` the jaw opening (1, -1..1 over the
jaw joint's range). Values outside [-1, 1] are clipped; the wrong shape or a NaN is a
``ValueError`` naming the action space, and nothing is stepped. The desired position stays in
the task's workspace box (``workspace``, m).

Observation (``spaces.Dict``, float64; ``gymnasium.wrappers.FlattenObservation`` makes it one
``Box``):

    joints               (N,)    every robot's q, in scene order (rad, m)
    tip_position         (R, 3)  each robot's tool tip (m, world)
    tip_wxyz             (R, 4)  each robot's tool orientation
    desired_position     (D, 3)  each driven robot's desired tip position (m)
    goal                 (D, 3)  each driven robot's goal (m)
    constraint_distance  (C,)    each scene constraint's distance minus its safe distance (m;
                                 < 0 is a violation), measured at the state after the step
    jaw                  (D,)    the jaws (rad), with jaw=True

``info``: ``qp_ok`` and ``qp_status`` of the last control period, ``failed_solves`` (of the
episode), ``active`` (the constraints that bound Problem (6) in any control period of the
step), ``violation`` (constraint id -> the worst violation in m during the step: every control
period's own QP rows for the constraints in the QP, and the state after the step for all),
``force`` ((D, 3) N: eq. (7)'s stiffness term, the force an operator holding the master at the
commanded pose would feel, in the master's frame), ``distance`` ((D,) m to the goals) and
``is_success``.

``obs_type`` (gym-aloha's and gym-pusht's names): ``"state"`` is the Dict above;
``"pixels"`` is ``{"endoscope": (h, w, 3) uint8}`` (a stereo camera: ``{"left": .., "right": ..}``),
the scene camera's image (``images.Endoscope``, at ``image_size`` (w, h), default 224 wide at the
camera's aspect; ``camera`` a CameraSpec for another camera); ``"pixels_agent_pos"`` is
``{"pixels": that, "agent_pos": (S,) float64}`` with agent_pos the LeRobot export's
``observation.state`` (``features.columns``). Pixels are a dict of cameras as gym-aloha gives them
(not gym-pusht's bare array), so lerobot's ``preprocess_observation`` names them
``observation.images.endoscope``, the exported datasets' key. ``render_mode``: ``"rgb_array"``
the endoscope image (a stereo camera's left eye), ``"sketch"`` the matplotlib top and front views,
``"human"`` the console.

Seeded and deterministic: ``reset(seed=s)`` and the same actions give the same observations
bit for bit (the session is deterministic; goals come from ``np_random``), the images too on
one machine (Mesa's llvmpipe draws the same pixels for the same state).
"""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controller.master_side import _impedance

from ..sim.readout import constraint_states
from ..sim.scene import Scene, load_scene, load_scene_file
from ..sim.session import Session
from .drive import Driver, turn, workspace_box
from .features import columns
from .images import Endoscope, observation_space

OBS_TYPES = ("state", "pixels", "pixels_agent_pos")
REWARD_SCALE = 100.0  # reward per step: -REWARD_SCALE * mean distance to the goals (m), i.e. in cm


def scene_of(scene) -> Scene:
    """A scene from an id of the catalog, a path to a scene file, or a Scene."""
    if isinstance(scene, Scene):
        return scene
    text = str(scene)
    if text.endswith(".toml") or Path(text).is_file():
        return load_scene_file(text)
    return load_scene(text)


class TeleopEnv(gym.Env):
    """See the module docstring. Subclasses set the goals, the reward and the end."""

    metadata = {"render_modes": ["rgb_array", "sketch", "human"], "render_fps": 20}

    def __init__(self, scene="dvrk_peg_transfer", *, robots=None, action_rate: float = 20.0,
                 rotation: bool = False, jaw: bool = False, safe: bool = True, max_step: float = 0.005,
                 max_rotation: float = 0.05, beta: float | None = None, workspace=None,
                 monitor: str = "period", render_mode: str | None = None, obs_type: str = "state",
                 image_size=None, camera=None):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type: one of {', '.join(map(repr, OBS_TYPES))}, got {obs_type!r}")
        self.obs_type = obs_type
        self.scene = scene_of(scene)
        self.session = s = Session(self.scene)
        names = [r.name for r in s.robots]
        self.driven = [names.index(n) if n in names else _unknown(n, names) for n in (robots or names)]
        dt = self.scene.controller.dt
        if not (isinstance(action_rate, (int, float)) and 0.0 < action_rate <= 1.0 / dt):
            raise ValueError(f"action_rate: must be in (0, {1.0 / dt:g}] Hz (one action per control period at "
                             f"most), got {action_rate!r}")
        self.periods = max(1, int(round(1.0 / (action_rate * dt))))
        self.metadata = {**self.metadata, "render_fps": 1.0 / (self.periods * dt)}
        if monitor not in ("period", "action"):
            raise ValueError(f"monitor: 'period' (every control period's QP rows) or 'action', got {monitor!r}")
        self.monitor = monitor
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.rotation, self.jaw, self.safe = bool(rotation), bool(jaw), bool(safe)
        self.max_step, self.max_rotation = float(max_step), float(max_rotation)
        if beta is not None:
            from ..sim.commands import params

            params(self.scene, {"beta": beta})  # InputError (a ValueError) for a beta out of [0, 1]
        self.beta = beta
        self.driver = Driver(s)
        if self.jaw:
            for i in self.driven:
                if s.rig.jaw_range(i) is None:
                    raise ValueError(f"jaw=True: robot {names[i]!r} has no jaw (no display joint)")
        self.block = 3 + (3 if self.rotation else 0) + (1 if self.jaw else 0)
        self.action_space = spaces.Box(-1.0, 1.0, (self.block * len(self.driven),), np.float32)
        D, R, C = len(self.driven), len(s.robots), len(self.scene.constraints)
        inf = np.inf
        obs = {
            "joints": spaces.Box(-inf, inf, (s.qp.N,), np.float64),
            "tip_position": spaces.Box(-inf, inf, (R, 3), np.float64),
            "tip_wxyz": spaces.Box(-1.0, 1.0, (R, 4), np.float64),
            "desired_position": spaces.Box(-inf, inf, (D, 3), np.float64),
            "goal": spaces.Box(-inf, inf, (D, 3), np.float64),
            "constraint_distance": spaces.Box(-inf, inf, (C,), np.float64),
        }
        if self.jaw:
            obs["jaw"] = spaces.Box(-inf, inf, (D,), np.float64)
        self.camera = None
        if obs_type != "state" or render_mode == "rgb_array":
            self.camera = Endoscope(s.rig, camera, image_size, "obs_type" if obs_type != "state" else "render_mode")
        self._state_index = np.array([k for _, k in columns(s.period_layout, s.rig, self.scene)[0]])
        self.observation_space = observation_space(obs_type, obs, self.camera, len(self._state_index))
        self.workspace = self._workspace() if workspace is None else workspace_box(workspace, D)
        lay = s.period_layout
        ids = [c.id for c in self.scene.constraints]
        self._viol = np.array([lay.constraint(c).violation.start for c in ids])
        self._active = np.array([lay.constraint(c).active.start for c in ids])
        self._ok = lay.head.ok.start
        self._rows = np.empty((self.periods, lay.size))
        self._console = None
        self._desired = self._goal = None
        self._row = np.empty(lay.size)

    # ------------------------------------------------------------------ the task (subclasses)
    def _workspace(self) -> np.ndarray:
        """(D, 2, 3): the box each driven robot's desired position stays in (m)."""
        tips = np.array([self.session.kins[i].tip.t for i in self.driven])
        return np.stack([tips - 0.04, tips + 0.04], axis=1)

    def _new_goals(self) -> np.ndarray:
        raise NotImplementedError

    def _reward(self, dist: np.ndarray) -> tuple[float, bool]:
        raise NotImplementedError

    def _task_info(self) -> dict:
        return {}

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        s = self.session
        s.reset()
        if self.beta is not None:
            s.set_params(beta=self.beta)
        if not self.safe:
            for c in self.scene.constraints:
                if not c.JOINT_SPACE and c.enabled:
                    s.set_constraint_enabled(c.id, False)
        self.driver.reset()
        tg = s.targets
        self._desired = np.array([tg[i].t_d for i in self.driven])
        self._wxyz = np.array([tg[i].r_d for i in self.driven])
        self._jaw = np.array([self.driver.jaw(i) for i in self.driven]) if self.jaw else None
        self._goal = self._new_goals()
        self._failed0 = s.failed_solves
        obs, dist = self._observe()
        info = {**self._info(True, "not stepped yet", (), {c.id: 0.0 for c in self.scene.constraints}, dist),
                **self._task_info()}
        self._last_frame = None
        return obs, info

    def step(self, action):
        if self._desired is None:
            raise RuntimeError("call reset() before step()")
        a = self._check(action)
        s = self.session
        for k, i in enumerate(self.driven):
            b = a[k * self.block:(k + 1) * self.block]
            lo, hi = self.workspace[k]
            self._desired[k] = np.clip(self._desired[k] + self.max_step * b[:3], lo, hi)
            if self.rotation:
                self._wxyz[k] = turn(self._wxyz[k], self.max_rotation * b[3:6])
            if self.jaw:
                jlo, jhi = s.rig.jaw_range(i)
                self._jaw[k] = jlo + 0.5 * (b[-1] + 1.0) * (jhi - jlo)
            self.driver.servo(i, self._desired[k], self._wxyz[k], None if self._jaw is None else self._jaw[k])
        if self.monitor == "period":
            for r in self._rows:
                s.step(1)
                s.period_row(r)
            rows = self._rows
        else:
            s.step(self.periods)
            s.period_row(self._rows[-1])
            rows = self._rows[-1:]
        v = rows[:, self._viol]
        worst = np.where(np.isnan(v), 0.0, v).max(axis=0)
        active = tuple(c.id for c, on in zip(self.scene.constraints, (rows[:, self._active] > 0.5).any(axis=0)) if on)
        ok = bool(rows[-1, self._ok] > 0.5)
        obs, dist = self._observe(worst)
        reward, terminated = self._reward(dist)
        res = s.last
        info = {**self._info(ok, res.status if res is not None else "", active,
                             {c.id: float(x) for c, x in zip(self.scene.constraints, self._worst_now)}, dist),
                **self._task_info()}
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), bool(terminated), False, info

    def render(self):
        """rgb_array: the endoscope image now ((h, w, 3) uint8; a stereo camera's left eye); sketch: the
        matplotlib top and front views (320 x 640); human: opens the console on the env's session."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: give render_mode='rgb_array', 'sketch' or 'human' "
                            "to make()")
            return None
        if self.render_mode == "human":  # the console, on the env's own session (its URL printed once)
            if self._console is None:
                self._console = open_console(self.session)
            return None
        if self.render_mode == "rgb_array":
            return next(iter(self.camera.images(self.session.snapshot()).values()))
        from .render import draw

        return draw(self)

    def close(self):
        if self._console is not None:
            self._console.stop()
            self._console = None
        if self.camera is not None:
            self.camera.close()

    # ------------------------------------------------------------------ helpers
    def _check(self, action) -> np.ndarray:
        space = self.action_space
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action: expected numbers for the action space {space}, got {action!r}") from None
        if a.shape != space.shape:
            raise ValueError(f"action: expected shape {space.shape} for the action space {space} "
                             f"({len(self.driven)} robot(s) x {self.block}), got shape {a.shape}; nothing was stepped")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action: every value must be finite for the action space {space}, got "
                             f"{a.tolist()}; nothing was stepped")
        return np.clip(a, -1.0, 1.0)

    def _observe(self, worst: np.ndarray | None = None) -> tuple[dict, np.ndarray]:
        s = self.session
        kins, q = s.kins, s.q
        margins, final = [], []
        for c in constraint_states(self.scene, s.specs, s.built, [s.enabled[c.id] for c in self.scene.constraints], q,
                                   kins):
            d = math.nan if c.distance is None else c.distance - c.safe_distance
            margins.append(d if math.isfinite(d) else 1.0)
            final.append(c.violation if math.isfinite(c.violation) else 0.0)
        self._worst_now = np.maximum(final, 0.0) if worst is None else np.maximum(worst, final)
        tips = np.array([k.tip.t for k in kins])
        dist = np.linalg.norm(tips[self.driven] - self._goal, axis=1)
        obs = {
            "joints": np.concatenate(q),
            "tip_position": tips,
            "tip_wxyz": np.array([k.rotation.r for k in kins]),
            "desired_position": self._desired.copy(),
            "goal": self._goal.copy(),
            "constraint_distance": np.array(margins),
        }
        if self.jaw:
            obs["jaw"] = np.array([self.driver.jaw(i) for i in self.driven])
        return self._shaped(obs), dist

    def _shaped(self, state: dict) -> dict:
        """The observation of ``obs_type`` from the state's dict."""
        if self.obs_type == "state":
            return state
        pixels = self.camera.images(self.session.snapshot())
        if self.obs_type == "pixels":
            return pixels
        self.session.period_row(self._row)
        return {"pixels": pixels, "agent_pos": self._row[self._state_index]}

    def _info(self, ok: bool, status: str, active, violation: dict, dist: np.ndarray) -> dict:
        s = self.session
        imp = s.impedance
        forces = []
        for k, i in enumerate(self.driven):
            r_reg, scale = self.driver.registration(i)
            forces.append(_impedance(r_reg, scale, s.targets[i].t_d, s.kins[i].tip.t, np.zeros(3), imp.eta_f,
                                     imp.eta_V))
        return {"qp_ok": ok, "qp_status": status, "failed_solves": s.failed_solves - self._failed0,
                "active": active, "violation": violation, "force": np.array(forces), "distance": dist,
                "is_success": bool(np.all(dist <= self.goal_tolerance))}

    goal_tolerance = 0.003


class ReachEnv(TeleopEnv):
    """Each driven robot's tool tip to a goal drawn uniformly in a box of ``goal_range`` (m, half
    side) around its start; some goals lie behind a constraint (under the board, across the other
    tool's shaft) and cannot be reached. Reward per step: -100 x the mean distance to the goals
    (m, so cm); the episode ends when every tip is within ``goal_tolerance`` of its goal."""

    def __init__(self, scene="dvrk_peg_transfer", *, goal_range: float = 0.03, goal_tolerance: float = 0.003,
                 **kwargs):
        self.goal_range, self.goal_tolerance = float(goal_range), float(goal_tolerance)
        super().__init__(scene, **kwargs)
        self._home = np.array([self.session.kins[i].tip.t for i in self.driven])

    def _workspace(self) -> np.ndarray:
        tips = np.array([self.session.kins[i].tip.t for i in self.driven])
        r = self.goal_range + 0.01
        return np.stack([tips - r, tips + r], axis=1)

    def _new_goals(self) -> np.ndarray:
        return self._home + self.np_random.uniform(-self.goal_range, self.goal_range, self._home.shape)

    def _reward(self, dist):
        return -REWARD_SCALE * float(dist.mean()), bool(np.all(dist <= self.goal_tolerance))


class PegTransferEnv(TeleopEnv):
    """The paper's dVRK peg transfer (Sec. V-A): the left tool (``robots``, default the scene's
    first robot) visits the pegs ``pegs`` (indices into the scene's board pegs; default P1..P4 of
    ``vfi-teleop experiment dvrk-beta``) at ``hold_height`` above their tops, in order, while the
    right tool holds still with its shaft in the way; ``beta`` (the scene's unless given) decides
    which tool yields when the shafts meet. A peg is reached when the tip comes within
    ``goal_tolerance`` of it; the goal is then the next peg. Reward per step: -100 x the
    distance to the current peg (m, so cm) + 10 per peg reached; the episode ends at the last
    peg. The workspace box is the board's top, from 5 mm under it to 80 mm above."""

    PEGS = (2, 0, 3, 5)  # the board's pegs P1 (10, 13) mm, P2 (-30, 13), P3 (-30, 43), P4 (10, 43)

    def __init__(self, scene="dvrk_peg_transfer", *, pegs=PEGS, hold_height: float = 0.015,
                 goal_tolerance: float = 0.002, robots=None, **kwargs):
        sc = scene_of(scene)
        board = sc.world.board
        if board is None or not board.pegs:
            raise ValueError(f"scene {sc.id!r}: the peg transfer needs a board with pegs (world.board)")
        try:
            xy = [board.pegs[int(k)] for k in pegs]
        except (IndexError, ValueError, TypeError):
            raise ValueError(f"pegs: indices into the board's {len(board.pegs)} pegs, got {pegs!r}") from None
        top = board.center[2] + 0.5 * board.size[2]
        self._board = (np.array(board.center), np.array(board.size), top)
        self.pegs = np.array([[board.center[0] + x, board.center[1] + y, top + board.peg_height + hold_height]
                              for x, y in xy])
        self.goal_tolerance = float(goal_tolerance)
        super().__init__(sc, robots=robots or [sc.robots[0].name], **kwargs)
        if len(self.driven) != 1:
            raise ValueError("robots: the peg transfer drives one tool (the left one)")

    def _workspace(self) -> np.ndarray:
        c, size, top = self._board
        lo = np.array([c[0] - 0.5 * size[0], c[1] - 0.5 * size[1], top - 0.005])
        hi = np.array([c[0] + 0.5 * size[0], c[1] + 0.5 * size[1], top + 0.080])
        return np.array([[lo, hi]])

    def _new_goals(self) -> np.ndarray:
        self.reached = 0
        return self.pegs[:1].copy()

    def _reward(self, dist):
        bonus = 0.0
        if dist[0] <= self.goal_tolerance and self.reached < len(self.pegs):
            self.reached += 1
            bonus = 10.0
            if self.reached < len(self.pegs):
                self._goal = self.pegs[self.reached:self.reached + 1].copy()
        return -REWARD_SCALE * float(dist[0]) + bonus, self.reached == len(self.pegs)

    def _task_info(self) -> dict:
        return {"pegs_reached": self.reached}

    def _info(self, ok, status, active, violation, dist):
        out = super()._info(ok, status, active, violation, dist)
        out["is_success"] = self.reached == len(self.pegs)
        return out


def _unknown(name, names):
    raise ValueError(f"robots: unknown robot {name!r}; robots: {', '.join(names)}")


def open_console(session):
    """The viser console of ``session`` (a loop that the env steps), on a free loopback port;
    prints its URL to stderr."""
    import sys

    from ..console import Console
    from ..runtime import SteppedLoop

    console = Console(SteppedLoop(session), port=0)
    print(f"vfi-teleop: the environment's console: {console.url}", file=sys.stderr, flush=True)
    return console

