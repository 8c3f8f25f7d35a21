"""``vfi-teleop sweep SPEC.toml``: a parameter study, one Ray task per run.

A sweep file::

    name = "beta"                      # optional: the study's name
    scene = "dvrk_peg_transfer"        # an id or a scene file (relative to the sweep file)
    record = false                     # each run's MCAP recording in OUT/recordings/

    [task]
    kind = "dvrk-beta"                 # dvrk-beta, infant (the paper's Sec. V) or env
    # kind = "env": env = "vfi_teleop/PegTransfer-v0", policy = "scripted" | "random" |
    # "module:function" (obs -> action), episodes = 1, steps = 400, seed = 0, [task.options] (make's)

    [grid]                             # every combination of these values
    beta = [0.01, 0.5, 0.99]           # a list, or { start = 0.01, stop = 0.99, num = 9 }
    "shaft_shaft.d_safe" = [0.008, 0.010]

    [random]                           # and/or `samples` random points (combined with each grid point)
    samples = 4
    seed = 0
    eta = { low = 20.0, high = 80.0 }  # uniform; log = true for log-uniform

Parameters: the controller's ``alpha``, ``beta``, ``eta``, ``eta_d``, the impedance's ``eta_f``
and ``eta_V``, every master's ``motion_scale``, and ``<constraint id>.<key>`` for a
constraint's live keys (``d_safe``, a plane's ``point``/``normal``, a sphere's ``center``/
``radius``, a box's ``center``/``half_extents``/``wxyz``), in SI units. Each run gets the scene
with its point's values and runs the task on it; its metrics and its parameters are one row of
the results table (``results.parquet``, ``results.csv``), with ``status`` (ok, error,
cancelled) and ``error``. ``plots/<metric>.png`` plots each metric against each swept
parameter.

A bad file is ``file:key: problem`` lines (``SweepError``) before anything starts. On Ray:
a run whose worker process dies is retried (``max_retries``), a run that raises is a row with
its error, Ctrl-C cancels the runs not done and writes the table of those that are.
"""

from __future__ import annotations

import dataclasses
import importlib
import itertools
import math
import sys
import time
import tomllib
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..sim.commands import PARAM_RANGES, check_param
from ..sim.errors import InputError, SceneError, problem_line
from ..sim.scene import Scene

CONTROLLER_PARAMS = ("alpha", "beta", "eta", "eta_d")
IMPEDANCE_PARAMS = ("eta_f", "eta_V")
MASTER_PARAMS = ("motion_scale",)
TASK_KINDS = ("dvrk-beta", "infant", "env")
POLICIES = ("random", "scripted")
TOP_KEYS = {"name", "scene", "record", "task", "grid", "random", "max_retries"}
TASK_KEYS = {"kind", "env", "policy", "episodes", "steps", "seed", "options"}
MAX_RUNS = 100_000


class SweepError(ValueError):
    """A bad sweep file: one ``file:key: problem`` line per problem."""


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A checked sweep file: the scene, the task, and every point (name -> value)."""

    source: str
    name: str
    scene: Scene
    task: dict
    params: tuple[str, ...]
    points: tuple[dict, ...]
    record: bool = False
    max_retries: int = 3


# ---------------------------------------------------------------------- the file
def load_sweep(path: str | Path, scene_loader: Callable[[str, Path], Scene] | None = None) -> Sweep:
    """The sweep of file ``path``, checked; SweepError with every problem otherwise."""
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, IsADirectoryError):
        raise SweepError(problem_line(src, "", "no such sweep file")) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(problem_line(src, "", f"not valid TOML: {exc}")) from None
    return parse_sweep(data, src, path.resolve().parent, scene_loader)


def parse_sweep(data: dict, src: str = "<sweep>", folder: Path | None = None,
                scene_loader: Callable[[str, Path], Scene] | None = None) -> Sweep:
    problems: list[str] = []

    def bad(key: str, problem: str) -> None:
        problems.append(problem_line(src, key, problem))

    for k in sorted(set(data) - TOP_KEYS):
        bad(k, f"unknown key; allowed: {', '.join(sorted(TOP_KEYS))}")
    scene = None
    scene_ref = data.get("scene", "dvrk_peg_transfer")
    if not isinstance(scene_ref, str):
        bad("scene", f"expected a scene id or a scene file, got {scene_ref!r}")
    else:
        try:
            scene = (scene_loader or _load_scene)(scene_ref, folder or Path.cwd())
        except (SceneError, ValueError) as exc:
            bad("scene", str(exc).splitlines()[0])
    task = _task(data.get("task", {}), bad)
    record = data.get("record", False)
    if not isinstance(record, bool):
        bad("record", f"expected true or false, got {record!r}")
    retries = data.get("max_retries", 3)
    if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 100:
        bad("max_retries", f"expected a whole number in [0, 100], got {retries!r}")
    grid = _table(data, "grid", bad)
    rand = _table(data, "random", bad)
    axes: dict[str, list] = {}
    for key, spec in grid.items():
        values = _values(spec, f"grid.{key}", bad)
        if values is not None:
            checked = [_param(scene, key, v, f"grid.{key}", bad) for v in values]
            if all(c is not None for c in checked):
                axes[key] = checked
    samples, seed = rand.pop("samples", None), rand.pop("seed", 0)
    ranges: dict[str, tuple[float, float, bool]] = {}
    if rand or samples is not None:
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            bad("random.samples", f"expected a whole number >= 1 of random points, got {samples!r}")
            samples = None
        if isinstance(seed, bool) or not isinstance(seed, int):
            bad("random.seed", f"expected a whole number, got {seed!r}")
            seed = 0
        if not rand:
            bad("random", "no parameter to draw; give e.g. eta = { low = 20.0, high = 80.0 }")
        for key, spec in rand.items():
            r = _range(spec, f"random.{key}", bad)
            if r is not None and key in axes:
                bad(f"random.{key}", "is also in [grid]; allowed: one of them")
            elif r is not None and all(_param(scene, key, v, f"random.{key}", bad) is not None for v in r[:2]):
                ranges[key] = r
    if not axes and not ranges and not problems:
        bad("grid", "empty: no parameter to sweep; give [grid] values (e.g. beta = [0.01, 0.5, 0.99]) or "
                    "[random] samples")
    points: list[dict] = []
    if not problems:
        grid_points = [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())] if axes else [{}]
        if ranges:
            rng = np.random.default_rng(seed)
            draws = [{k: _draw(rng, *r) for k, r in ranges.items()} for _ in range(samples)]
            points = [{**g, **d} for g in grid_points for d in draws]
        else:
            points = grid_points
        if len(points) > MAX_RUNS:
            bad("grid", f"{len(points)} runs; allowed: at most {MAX_RUNS}")
        if task.get("kind") == "dvrk-beta" and scene is not None and scene.id != "dvrk_peg_transfer":
            bad("scene", f"task dvrk-beta runs on the dVRK scene (dvrk_peg_transfer or a copy of it), got {scene.id!r}")
    if problems:
        raise SweepError("\n".join(problems))
    return Sweep(src, str(data.get("name", Path(src).stem)), scene, task, tuple(axes) + tuple(ranges),
                 tuple(points), record, retries)


def _load_scene(ref: str, folder: Path) -> Scene:
    from ..sim.scene import load_scene, load_scene_file

    if ref.endswith(".toml"):
        p = Path(ref)
        return load_scene_file(p if p.is_absolute() else folder / p)
    return load_scene(ref)


def _table(data: dict, key: str, bad) -> dict:
    t = data.get(key, {})
    if not isinstance(t, dict):
        bad(key, f"expected a table, got {t!r}")
        return {}
    return dict(t)


def _task(t: Any, bad) -> dict:
    if not isinstance(t, dict):
        bad("task", f"expected a table, got {t!r}")
        return {}
    for k in sorted(set(t) - TASK_KEYS):
        bad(f"task.{k}", f"unknown key; allowed: {', '.join(sorted(TASK_KEYS))}")
    kind = t.get("kind", "dvrk-beta")
    if kind not in TASK_KINDS:
        bad("task.kind", f"unknown task {kind!r}; allowed: {', '.join(TASK_KINDS)}")
    out = {"kind": kind}
    if kind == "env":
        from . import ENV_IDS

        env = t.get("env", "vfi_teleop/PegTransfer-v0")
        if env not in ENV_IDS:
            bad("task.env", f"unknown environment {env!r}; allowed: {', '.join(ENV_IDS)}")
        policy = t.get("policy", "scripted")
        if not isinstance(policy, str) or (policy not in POLICIES and ":" not in policy):
            bad("task.policy", f"unknown policy {policy!r}; allowed: {', '.join(POLICIES)} or module:function")
        for k, lo in (("episodes", 1), ("steps", 1)):
            v = t.get(k, {"episodes": 1, "steps": 400}[k])
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= 1_000_000:
                bad(f"task.{k}", f"expected a whole number in [{lo}, 1000000], got {v!r}")
            out[k] = v
        seed = t.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            bad("task.seed", f"expected a whole number, got {seed!r}")
        options = t.get("options", {})
        if not isinstance(options, dict):
            bad("task.options", f"expected a table of the environment's options, got {options!r}")
        out.update(env=env, policy=policy, seed=seed, options=options)
    else:
        for k in sorted(set(t) & (TASK_KEYS - {"kind"})):
            bad(f"task.{k}", f"only for kind = \"env\"; task {kind} takes none")
    return out


def _values(spec: Any, key: str, bad) -> list | None:
    if isinstance(spec, dict):
        extra = set(spec) - {"start", "stop", "num"}
        if extra or not {"start", "stop", "num"} <= set(spec):
            bad(key, "expected a list of values or { start, stop, num }")
            return None
        a, b, n = spec["start"], spec["stop"], spec["num"]
        if not all(_finite(x) for x in (a, b)) or isinstance(n, bool) or not isinstance(n, int) or n < 1:
            bad(key, f"start and stop must be finite numbers and num a whole number >= 1, got {spec!r}")
            return None
        return [float(x) for x in np.linspace(a, b, n)]
    if not isinstance(spec, list):
        bad(key, f"expected a list of values or {{ start, stop, num }}, got {spec!r}")
        return None
    if not spec:
        bad(key, "empty list: a swept parameter needs at least one value")
        return None
    return spec


def _range(spec: Any, key: str, bad) -> tuple[float, float, bool] | None:
    if not isinstance(spec, dict) or not {"low", "high"} <= set(spec) or set(spec) - {"low", "high", "log"}:
        bad(key, f"expected {{ low, high }} (and log = true for log-uniform), got {spec!r}")
        return None
    lo, hi, log = spec["low"], spec["high"], spec.get("log", False)
    if not (_finite(lo) and _finite(hi) and lo <= hi) or not isinstance(log, bool) or (log and lo <= 0):
        bad(key, f"low <= high, finite (> 0 with log = true), got {spec!r}")
        return None
    return float(lo), float(hi), log


def _draw(rng, lo: float, hi: float, log: bool) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))) if log else rng.uniform(lo, hi))


def _finite(x) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)


def _param(scene: Scene | None, key: str, value: Any, where: str, bad) -> Any:
    """``value`` checked for parameter ``key`` (None after reporting a problem)."""
    if scene is None:
        return value
    try:
        return check_value(scene, key, value)
    except (InputError, ValueError) as exc:
        bad(where, str(exc))
        return None


def check_value(scene: Scene, key: str, value: Any) -> Any:
    """``value`` if allowed for parameter ``key`` of ``scene``, else ValueError ``problem``."""
    if key in PARAM_RANGES:
        return check_param(key, value, scene.controller.dt)
    cid, dot, live = key.partition(".")
    specs = {c.id: c for c in scene.constraints}
    if not dot or cid not in specs:
        allowed = ", ".join([*CONTROLLER_PARAMS, *IMPEDANCE_PARAMS, *MASTER_PARAMS,
                             *(f"{c}.d_safe" for c in specs)])
        raise ValueError(f"unknown parameter {key!r}; allowed: {allowed}, or <constraint>.<key> for a "
                         "constraint's live keys")
    try:
        specs[cid].edited(scene.world, {live: value})
    except ValueError as exc:
        raise ValueError(f"{cid}: {exc}") from None
    return [float(x) for x in value] if isinstance(value, list) else float(value)


def scene_with(scene: Scene, point: dict) -> Scene:
    """``scene`` with the values of ``point`` (checked by ``check_value``)."""
    ctl = {k: v for k, v in point.items() if k in CONTROLLER_PARAMS}
    imp = {k: v for k, v in point.items() if k in IMPEDANCE_PARAMS}
    update: dict[str, Any] = {}
    if ctl:
        update["controller"] = scene.controller.model_copy(update=ctl)
    if imp:
        update["impedance"] = scene.impedance.model_copy(update=imp)
    if "motion_scale" in point:
        update["masters"] = [m.model_copy(update={"motion_scale": point["motion_scale"]}) for m in scene.masters]
    edits: dict[str, dict] = {}
    for k, v in point.items():
        cid, dot, live = k.partition(".")
        if dot:
            edits.setdefault(cid, {})[live] = v
    if edits:
        update["constraints"] = [c.edited(scene.world, edits[c.id]) if c.id in edits else c
                                 for c in scene.constraints]
    return scene.model_copy(update=update)


# ---------------------------------------------------------------------- one run
def run_point(task: dict, scene: Scene, point: dict, tasks: dict[str, Callable], record: Path | None) -> dict:
    """The metrics of one run (a flat dict of numbers), or raises."""
    return tasks[task["kind"]](task, scene_with(scene, point), record)


def env_task(task: dict, scene: Scene, record: Path | None) -> dict:
    """A gym env with a policy: the mean return, pegs reached (peg transfer), success, the worst
    violation of each constraint enabled in the scene (m) and the peak eq. (7) force (N)."""
    import gymnasium as gym

    from . import register_envs

    register_envs()
    env = gym.make(task["env"], scene=scene, **task.get("options", {}))
    policy = _policy(task["policy"], env)
    rec = None
    returns, successes, pegs, worst, peak = [], 0, [], {}, 0.0
    u = env.unwrapped
    ids = [c.id for c in scene.constraints if c.enabled]
    for e in range(task["episodes"]):
        obs, info = env.reset(seed=task["seed"] + e)
        env.action_space.seed(task["seed"] + e)
        if record is not None and e == 0:  # the first episode: a recording is one run from one start
            from ..recording.stepped import McapRecording

            rate = 1.0 / (u.periods * u.session.params.dt)
            rec = McapRecording(u.session, record, {"sweep_task": task["env"]}, rate_hz=rate)
        total = 0.0
        for _ in range(task["steps"]):
            obs, r, term, trunc, info = env.step(policy(obs))
            total += r
            for c in ids:
                worst[c] = max(worst.get(c, 0.0), info["violation"][c])
            peak = max(peak, float(np.linalg.norm(info["force"], axis=1).max()))
            if term or trunc:
                break
        if rec is not None:
            rec.close()
            rec = None
        returns.append(total)
        successes += bool(info["is_success"])
        pegs.append(info.get("pegs_reached", 0))
    env.close()
    out = {"mean_return": float(np.mean(returns)), "success_rate": successes / task["episodes"],
           "peak_force_n": peak, "failed_solves": int(u.session.failed_solves)}
    if hasattr(u, "pegs"):  # the peg transfer
        out["pegs_reached"] = float(np.mean(pegs))
    out.update({f"max_violation_{c}_m": worst.get(c, 0.0) for c in ids})
    return out


def _policy(name: str, env) -> Callable:
    if name == "random":
        return lambda obs: env.action_space.sample()
    if name == "scripted":
        u = env.unwrapped

        def toward_goal(obs):  # each tool straight at its goal, at most a full step per action
            d = (obs["goal"] - obs["desired_position"]) / u.max_step
            a = np.zeros(env.action_space.shape, np.float32)
            for k in range(len(u.driven)):
                a[k * u.block:k * u.block + 3] = np.clip(d[k], -1, 1)
            return a

        return toward_goal
    module, _, fn = name.partition(":")
    return getattr(importlib.import_module(module), fn)


# ---------------------------------------------------------------------- on Ray
def _remote_run(index: int, task: dict, scene: Scene, point: dict, tasks: dict, record_dir: str | None) -> dict:
    """One Ray task: the row of point ``index`` (its error in the row when it raises)."""
    import os

    t0 = time.perf_counter()
    row: dict[str, Any] = {"run": index, **_flat_point(point)}
    rec = None if record_dir is None else Path(record_dir) / f"run_{index:05d}.mcap"
    try:
        partial = None if rec is None else rec.with_suffix(".part")
        metrics = run_point(task, scene, point, tasks, partial)
        if partial is not None and partial.exists():
            partial.replace(rec)  # a retried run (its worker killed) writes its file anew
        row.update(status="ok", error="", **metrics)
    except Exception as exc:  # noqa: BLE001 - a run that raises is a row of the table, not the sweep's end
        last = traceback.extract_tb(exc.__traceback__)[-1]
        row.update(status="error", error=f"{type(exc).__name__}: {exc} ({Path(last.filename).name}:{last.lineno})")
    import ray

    row.update(node=ray.get_runtime_context().get_node_id()[:12], pid=os.getpid(), wall_s=time.perf_counter() - t0)
    return row


def _flat_point(point: dict) -> dict:
    out = {}
    for k, v in point.items():
        if isinstance(v, list):
            out.update({f"{k}[{j}]": x for j, x in enumerate(v)})
        else:
            out[k] = v
    return out


class Bar:
    """``runs N: done D, failed F, cancelled C, left L [####    ]`` on stderr (a line per change
    when not a terminal)."""

    def __init__(self, total: int, stream=sys.stderr):
        self.total, self.stream = total, stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.last = None

    def show(self, done: int, failed: int, cancelled: int = 0, end: bool = False) -> None:
        left = self.total - done - failed - cancelled
        state = (done, failed, cancelled)
        if state == self.last and not end:
            return
        self.last = state
        k = int(25 * (self.total - left) / max(self.total, 1))
        text = (f"runs {self.total}: done {done}, failed {failed}"
                + (f", cancelled {cancelled}" if cancelled else "") + f", left {left} [{'#' * k:<25}]")
        if self.tty:
            self.stream.write("\r" + text + ("\n" if end else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def run_sweep(sweep: Sweep, out: str | Path, tasks: dict[str, Callable], address: str | None = None,
              num_cpus: int | None = None, bar: Bar | None = None, resources: dict | None = None) -> dict:
    """Every point of ``sweep`` as a Ray task; writes OUT/results.{parquet,csv}, OUT/plots/*.png
    (and OUT/recordings/*.mcap when the sweep records); returns {"rows", "cancelled", "out"}.
    Without ``address`` Ray starts on this machine (``num_cpus`` of it) and stops at the end."""
    import ray

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rec_dir = None
    if sweep.record:
        rec_dir = out / "recordings"
        rec_dir.mkdir(exist_ok=True)
    started = False
    if not ray.is_initialized():
        if address is None:
            # "local": a Ray of its own, even when another one runs on this machine (ray.init() would join it)
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                     object_store_memory=OBJECT_STORE, runtime_env=_runtime_env())
        else:
            ray.init(address=address, log_to_driver=False, runtime_env=_runtime_env())
        started = True
    bar = bar or Bar(len(sweep.points))
    rows: dict[int, dict] = {}
    cancelled = False

    def show(end: bool = False) -> None:
        st = [r["status"] for r in rows.values()]
        bar.show(st.count("ok"), st.count("error"), st.count("cancelled"), end)

    try:
        # SPREAD: the runs go to every node of a cluster, not first to fill the driver's
        remote = ray.remote(max_retries=sweep.max_retries, retry_exceptions=False, num_cpus=1,
                            resources=resources or None, scheduling_strategy="SPREAD")(_remote_run)
        scene_ref = ray.put(sweep.scene)
        pending = {remote.remote(i, sweep.task, scene_ref, p, tasks, None if rec_dir is None else str(rec_dir)): i
                   for i, p in enumerate(sweep.points)}
        show()
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for ref in ready:
                    i = pending.pop(ref)
                    try:
                        rows[i] = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - out of retries (a worker killed each time)
                        rows[i] = {"run": i, **_flat_point(sweep.points[i]), "status": "error",
                                   "error": f"{type(exc).__name__}: {str(exc).splitlines()[0]}"}
                show()
        except KeyboardInterrupt:
            cancelled = True
            if not started:  # on a cluster of someone else's: stop our runs there (not force: Ray may abort)
                for ref in pending:
                    ray.cancel(ref)
            # a Ray of our own: its shutdown below ends the runs; cancelling them first raced with runs
            # finishing and Ray aborted the driver ("Tried to complete task that was not pending")
            for i in pending.values():
                rows[i] = {"run": i, **_flat_point(sweep.points[i]), "status": "cancelled",
                           "error": "cancelled (Ctrl-C)"}
        show(end=True)
        table = [rows[i] for i in sorted(rows)]
        write_results(table, sweep, out)  # before Ray stops: what is done is kept whatever happens next
    finally:
        if started:
            ray.shutdown()
    return {"rows": table, "cancelled": cancelled, "out": out}


OBJECT_STORE = 128 * 2**20  # bytes: a run's arguments and rows are small


def _runtime_env() -> dict:
    """Ray's workers import this package from the folder the driver does (a source tree in
    front of an installed copy), where that folder exists."""
    import os

    root = str(Path(__file__).resolve().parents[2])
    rest = os.environ.get("PYTHONPATH", "")
    return {"env_vars": {"PYTHONPATH": root + (os.pathsep + rest if rest else "")}}


RUN_COLUMNS = ("node", "pid", "wall_s")
"""Columns that say where and how fast a run ran: they differ between two runs of one sweep."""


def write_results(table: list[dict], sweep: Sweep, out: Path) -> None:
    import pandas as pd

    df = pd.DataFrame(table)
    front = ["run", *[c for c in df.columns if c in _flat_point(sweep.points[0] if sweep.points else {})],
             "status", "error"]
    df = df[[c for c in front if c in df.columns] + [c for c in df.columns if c not in front]]
    tmp = out / "results.parquet.part"
    df.to_parquet(tmp, index=False)
    tmp.replace(out / "results.parquet")
    df.to_csv(out / "results.csv", index=False)
    plot_results(df, sweep, out / "plots")


def plot_results(df, sweep: Sweep, folder: Path) -> list[Path]:
    """One PNG per metric: the metric against each swept (scalar) parameter, a panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(exist_ok=True)
    ok = df[df["status"] == "ok"] if "status" in df else df
    params = [p for p in sweep.params if p in df.columns]
    skip = {"run", "status", "error", *RUN_COLUMNS, *params}
    metrics = [c for c in df.columns if c not in skip and not c.startswith(tuple(f"{p}[" for p in sweep.params))
               and df[c].dtype.kind in "fiub"]
    paths = []
    for m in metrics:
        fig, axes = plt.subplots(1, max(len(params), 1), figsize=(4.2 * max(len(params), 1), 3.3), squeeze=False)
        for ax, p in zip(axes[0], params):
            if len(ok):
                d = ok.sort_values(p)
                ax.plot(d[p], d[m], "o-" if len(params) == 1 else "o", ms=4)
            ax.set_xlabel(p)
            ax.set_ylabel(m)
            ax.grid(alpha=0.3)
        fig.suptitle(f"{sweep.name}: {m}", fontsize=9)
        fig.tight_layout()
        paths.append(folder / f"{m}.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths
