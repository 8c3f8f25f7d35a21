"""The report's sections measured in this process: steps, periods, kinematics, consoles, envs.

Each section is a function returning its markdown (a title, the command, what is measured, a
table); ``report.SECTIONS`` orders them with the served ones (``report_served``).
"""

from __future__ import annotations

from pathlib import Path

STEPS = 5000
SOLVERS = ("daqp", "gi", "quadprog")


def _us(d: dict) -> str:
    return f"{d['median']:.1f} | {d['p99']:.1f}"


def control_step() -> str:
    from controller import daqp_native

    from .bench import bench

    rows = []
    for s in SOLVERS:
        r = bench(steps=STEPS, solver=s)
        rows.append(f"| {s} | {_us(r['step_us'])} | {_us(r['solve_us'])} | {_us(r['kinematics_us'])} | "
                    f"{r['failed_solves']} |")
    return ("## Control step, dVRK-shaped problem\n\n"
            f"`vfi-teleop bench step --steps {STEPS} --solver {','.join(SOLVERS)}`: two PSMs, a shaft-shaft segment "
            "constraint coupling them, a tip-board plane per arm, joint limits, moving targets. A step is both "
            "robots' kinematics, Problem (6) assembled and solved, and the integration. Times in us; solve is the "
            "one compiled call of assembly and solve (daqp, gi) or the solver call (others). DAQP's C solver "
            f"is called from the compiled step: {daqp_native.REASON}.\n\n"
            "| solver | step median | step p99 | solve median | solve p99 | kinematics/robot median | p99 | failed |\n"
            "|---|---|---|---|---|---|---|---|\n" + "\n".join(rows))


def control_period() -> str:
    from .bench_period import period_cost, ring_scaling

    c = period_cost(STEPS)
    rows = [f"| {r['robots']} | {r['rows']} | {_us(r['step_us'])} | {_us(r['row_us'])} | {r['failed_solves']} |"
            for r in ring_scaling()]
    return ("## Control period\n\n"
            f"`vfi-teleop bench period --steps {STEPS}`: what the real-time loop does each period, "
            "`Session.step(1)` (the master side, Problem (6), the integration, the kinematics, eq. (7): one "
            "compiled call, `app/sim/control_period.py`) and `Session.period_row`, against the compiled built-in "
            f"step of the same run (Control step). Scene {c['scene']}, every master circling 20 mm at 0.5 Hz. "
            "Times in us.\n\n"
            "| | median | p99 |\n|---|---|---|\n"
            f"| compiled built-in step | {_us(c['compiled_step_us'])} |\n"
            f"| `Session.step` | {_us(c['step_us'])} |\n| `period_row` | {_us(c['row_us'])} |\n"
            f"| step + row | {_us(c['period_us'])} |\n\n"
            f"Step + row over the compiled built-in step (medians): **{c['ratio']:.2f}x**.\n\n"
            "N PSMs around a board (`bench_period.psm_ring`), every pair's shaft-shaft constraint, a tip plane "
            "each and joint limits; rows: the VFI rows of Problem (6).\n\n"
            "| robots | VFI rows | step median | step p99 | row median | row p99 | failed |\n"
            "|---|---|---|---|---|---|---|\n" + "\n".join(rows))


def scene_steps() -> str:
    from ..sim.scene import scene_ids
    from .bench import bench

    rows = []
    for sid in scene_ids():
        for s in SOLVERS[:2]:
            r = bench(steps=STEPS, solver=s, scene=sid)
            rows.append(f"| {sid} | {s} | {_us(r['step_us'])} | {_us(r['solve_us'])} | {r['failed_solves']} |")
    return ("## Scene steps\n\n"
            f"`vfi-teleop bench step --steps {STEPS} --scene ID --solver daqp,gi`: a scene's whole `Session.step` "
            "(mapping, kinematics, QP, integration, impedance) while every master circles 20 mm at 0.5 Hz. "
            "Times in us.\n\n"
            "| scene | solver | step median | step p99 | solve median | solve p99 | failed |\n"
            "|---|---|---|---|---|---|---|\n"
            + "\n".join(rows))


def _urdf_robots() -> list:
    """The robots of the built-in panda_laparoscopy scene and of the README's example.

    Both are from example-robot-data: none when that package is not installed.
    """
    import tempfile

    from ..sim.rig import Rig
    from ..sim.scene import load_scene, load_scene_file, scene_ids
    from .bench_meshes import readme_example

    if "panda_laparoscopy" not in scene_ids():
        return []
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "my_scene.toml"
        path.write_text(readme_example(), encoding="utf-8")
        return [Rig(load_scene("panda_laparoscopy")).robots[0], Rig(load_scene_file(path)).robots[0]]


def kinematics() -> str:
    from robots import psm, smartarm
    from robots.bench import bench_kinematics

    rows = []
    for make in (psm, smartarm, *(lambda r=r: r for r in _urdf_robots())):
        for compiled in (True, False):
            robot = make()
            robot.compiled = robot.compiled and compiled
            r = bench_kinematics(robot, STEPS)
            path = "compiled (robots/_kernel.py)" if compiled else "pinocchio"
            rows.append(f"| {r['robot']} | {r['n']} | {path} | {r['median_us']:.1f} | {r['p99_us']:.1f} |")
    return ("## Robot kinematics\n\n"
            f"`python -m robots.bench --steps {STEPS}` (and `--pinocchio`): one `Robot.kinematics(q)` call (tip, "
            "rotation, shaft and their Jacobians as one flat block) at random q. Times in us. The compiled "
            "forward kinematics is ours: it is the per-step robot cost of every control period, and pinocchio's "
            "path (the fallback for joint types the kernel does not know) is the comparison. The URDF robots of "
            "example-robot-data (the Panda of `panda_laparoscopy`, the xArm 7 of the README's own-robot example, "
            "each with a tool declared in its scene) run the same compiled kernel.\n\n"
            "| robot | joints | path | median | p99 |\n|---|---|---|---|---|\n" + "\n".join(rows))


def _time_us(fn, args_list) -> tuple[float, float]:
    import time

    import numpy as np

    for a in args_list[:50]:
        fn(a)
    out = []
    for a in args_list:
        t0 = time.perf_counter()
        fn(a)
        out.append(time.perf_counter() - t0)
    us = 1e6 * np.asarray(out)
    return float(np.median(us)), float(np.percentile(us, 99))


def robot_visuals() -> str:
    import numpy as np

    from robots import psm, smartarm

    from ..console.robot import RobotVisual

    class Null:  # what RobotVisual needs of viser's scene, without a server
        def add_frame(self, name, **kw):
            return type("H", (), {"position": None, "wxyz": None})()

        add_mesh_simple = lambda self, name, v, f, **kw: None  # noqa: E731

    rows = []
    rng = np.random.default_rng(0)
    for make in (psm, smartarm):
        r = make()
        v = RobotVisual(Null(), r, "/r")
        qs = [r.q_min + rng.random(r.n) * (r.q_max - r.q_min) for _ in range(1000)]
        ours = _time_us(v._poses, qs)
        links = list(v._names)

        def yourdfpy(q, r=r, links=links):
            r.urdf.update_cfg(r.display_vector(q))
            return [r.urdf.get_transform(link) for link in links]

        ref = _time_us(yourdfpy, qs)
        rows.append(f"| {r.name} | {len(links)} | {ours[0]:.1f} | {ours[1]:.1f} | {ref[0]:.1f} | {ref[1]:.1f} |")
    return ("## Console: posing a robot's links\n\n"
            "`app/console/robot.py` poses the links itself (a private pinocchio Data) instead of yourdfpy's "
            "scene graph, which `viser.extras.ViserUrdf` uses: the render thread shares the GIL with the server "
            "(and, with `VFI_TELEOP_CONTROL_PROCESS=0`, with the control loop). World poses of every drawn link "
            "at random q, us per call.\n\n"
            "| robot | links | ours median | ours p99 | yourdfpy median | yourdfpy p99 |\n|---|---|---|---|---|---|\n"
            + "\n".join(rows))


def mesh_open() -> str:
    import tempfile

    from .bench_meshes import REOPENS, bench_open, readme_example

    rows = []
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "my_scene.toml"
        path.write_text(readme_example(), encoding="utf-8")
        for ref in ("panda_laparoscopy", str(path), "dvrk_peg_transfer"):
            try:
                r = bench_open(ref)
            except ValueError as exc:  # the scene is unavailable (example-robot-data not installed)
                rows.append(f"| {Path(ref).stem} | unavailable: {str(exc).splitlines()[0]} | | | | | |")
                continue
            rows.append(f"| {r['scene']} | {', '.join(r['robots'])} | {r['mesh_files']} | {r['mesh_mb']:.1f} | "
                        f"{r['triangles_drawn']} | {r['first_s']:.2f} | {r['reopen_s']:.2f} |")
    return ("## Opening a console on URDF meshes\n\n"
            "`python -m app.tools.bench_meshes SCENE`: building the scene's robots and a console on them (viser "
            "server, robots with their meshes, world, panel). First: an empty mesh cache, every mesh file parsed "
            "(trimesh) and simplified once; reopen: the cache filled (median of "
            f"{REOPENS}). `my_arm` is the README's own-robot example (the xArm 7, STL meshes), "
            "`panda_laparoscopy` the built-in Panda (DAE meshes); the dVRK scene's primitives for comparison. "
            "Floors: first open under 3 s, reopen under 0.5 s.\n\n"
            "| scene | robots | mesh files | MB | triangles drawn | first open s | reopen s |\n"
            "|---|---|---|---|---|---|---|\n" + "\n".join(rows))




LEARN_EPISODES = 100
LEARN_STEPS = 200  # steps an episode (10 s at 20 Hz)


def learning_envs() -> str:
    """The Learning environments section: violations with and without the VFIs, env steps a second.

    Random actions in vfi_teleop/PegTransfer-v0 with the QP's VFIs and without (the unsafe
    baseline), in two processes; env steps a second for one env and a vector of 2 (async), per
    observation type (``ENV_RATES``: the state and the endoscope images).
    """
    from concurrent.futures import ProcessPoolExecutor

    import app.learn  # noqa: F401

    from ..learn.safety import random_violations

    with ProcessPoolExecutor(2) as pool:
        futures = {safe: pool.submit(random_violations, LEARN_EPISODES, LEARN_STEPS, safe, 0) for safe in (True, False)}
        res = {safe: f.result() for safe, f in futures.items()}
    rates = [(obs, size, *_env_rates({"obs_type": obs, "image_size": size} if size else {}, n))
             for obs, size, n in ENV_RATES]
    from ..sim.scene import load_scene

    kinds = {c.id: c.kind for c in load_scene("dvrk_peg_transfer").constraints}
    rows = []
    for cid, w in res[True]["worst"].items():
        u = res[False]["worst"][cid]
        rows.append(f"| {cid} | {kinds[cid]} | {1e6 * w:.3f} | {res[True]['violating_steps'][cid]} | "
                    f"{1e3 * u:.2f} | {res[False]['violating_steps'][cid]} |")
    steps = res[True]["steps"]
    return ("## Learning environments\n\n"
            f"`app.learn.safety.random_violations`: {LEARN_EPISODES} episodes of {LEARN_STEPS} uniformly random "
            "actions (20 Hz, 5 mm steps of the left tool's desired position) in `vfi_teleop/PegTransfer-v0`, with the "
            "QP's VFIs (the safety layer) and without them (`safe=False`, the same env with the constraints off; joint "
            f"limits stay). {steps} steps each. A step's violation is its worst: every control period's QP rows for "
            "the constraints in the QP and the state after the step for all (without the QP only the latter, at "
            "20 Hz, so the unsafe column is a lower bound). Failed solves: "
            f"{res[True]['failed_solves']} with the QP, {res[False]['failed_solves']} without.\n\n"
            "| constraint | kind | worst with the QP (um) | steps > 1 um | worst without (mm) | steps > 1 um |\n"
            "|---|---|---|---|---|---|\n" + "\n".join(rows) +
            "\n\nEnv steps a second of `vfi_teleop/PegTransfer-v0` (each step is 50 control periods of Problem (6) "
            "and the period rows; the image observations add one endoscope image, `app.render` on Mesa's llvmpipe), "
            "for one env and a vector of 2 (`gymnasium.make_vec`, async, 2 processes started by spawn):\n\n"
            "| obs_type | image (w x h) | one env (steps/s) | vector of 2 (steps/s) |\n|---|---|---|---|\n" +
            "\n".join(f"| {obs} | {f'{sz[0]} x {sz[1]}' if sz else '-'} | {one:.0f} | {two:.0f} |"
                      for obs, sz, one, two in rates))


ENV_RATES = (("state", None, 400), ("pixels", (224, 168), 200), ("pixels_agent_pos", (224, 168), 200),
             ("pixels", (640, 480), 100))
"""(obs_type, image_size, steps measured) of the env rates' rows."""


def _env_rates(kwargs: dict, n: int) -> tuple[float, float]:
    """Steps a second of PegTransfer-v0 with ``kwargs``: one env, and a vector of 2 (async, spawned)."""
    import time

    import gymnasium as gym

    env = gym.make("vfi_teleop/PegTransfer-v0", **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(10):
        env.step(env.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(n):
        env.step(env.action_space.sample())
    one = n / (time.perf_counter() - t0)
    env.close()
    vec = gym.make_vec("vfi_teleop/PegTransfer-v0", num_envs=2, vectorization_mode="async",
                       vector_kwargs={"context": "spawn"}, **kwargs)
    vec.reset(seed=0)
    for _ in range(5):
        vec.step(vec.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(n // 2):
        vec.step(vec.action_space.sample())
    two = n / (time.perf_counter() - t0)
    vec.close()
    return one, two


def own_code() -> str:
    return ("## Our own code where a library exists\n\n"
            "- `gi` (`controller/gi.py`): a Goldfarb-Idnani QP solver, opt-in only (`--solver gi`); DAQP is the "
            "default. Kept because it is tested against DAQP and quadprog and compares with it above.\n"
            "- The DAQP binding (`controller/daqp_native.py`): DAQP's own C entry point, called from the compiled "
            "step instead of through `daqp.solve`, so the step has no Python between assembly and solve and "
            "costs what the step with gi costs (above). It checks itself against `daqp.solve` at import and "
            "falls back to it.\n"
            "- Compiled forward kinematics (`robots/_kernel.py`) instead of pinocchio per step: see Robot kinematics.\n"
            "- The console's link poses (`app/console/robot.py`) instead of yourdfpy's scene graph: see above.\n"
            "- The CDR encoding of recordings (`app/recording/ros2.py`) instead of mcap-ros2-support's encoder: see "
            "Recording (the files are still written by the `mcap` library, decoded by mcap-ros2-support).")
