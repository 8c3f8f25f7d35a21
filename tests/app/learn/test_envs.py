"""The Gymnasium environments: registered, checked by Gymnasium, deterministic, vectorised,
rendered, and safe: random actions never push a tool through a VFI, and without the VFIs they do."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the [learn] extra (make test installs it)")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import app.learn  # noqa: E402,F401  (registers the ids)
from app.learn import ENV_IDS  # noqa: E402

SCENES = __import__("pathlib").Path(__file__).resolve().parents[3] / "scenes"


def _actions(env, n, seed=5):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.2, 1.2, env.action_space.shape).astype(np.float32) for _ in range(n)]


def _run(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return out


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_every_env_passes_gymnasiums_checker_and_renders(env_id):
    env = gym.make(env_id, render_mode="sketch")
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    img = env.render()
    assert img.shape == (320, 640, 3) and img.dtype == np.uint8
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 10  # a picture, not a blank
    env.close()


def test_reach_takes_a_scene_file_by_path_and_options():
    env = gym.make("vfi_teleop/Reach-v0", scene=str(SCENES / "dvrk_peg_transfer.toml"), rotation=True, jaw=True)
    assert env.action_space.shape == (2 * 7,)
    obs, info = env.reset(seed=1)
    assert set(obs) == {"joints", "tip_position", "tip_wxyz", "desired_position", "goal", "constraint_distance",
                        "jaw"}
    assert obs["joints"].shape == (12,) and obs["constraint_distance"].shape == (7,)
    a = np.zeros(14, np.float32)
    a[6] = 1.0  # left jaw fully open
    a[3:6] = [0.0, 0.0, 1.0]  # left tool: turn about world z
    for _ in range(10):
        obs, r, term, trunc, info = env.step(a)
    jlo, jhi = env.unwrapped.session.rig.jaw_range(0)
    assert obs["jaw"][0] == pytest.approx(jhi, abs=1e-6)
    w0 = env.unwrapped.session.targets[0].r_d
    assert abs(w0 @ obs["tip_wxyz"][0]) > 0.999  # the tool turned with its desired orientation
    assert info["qp_ok"] and info["failed_solves"] == 0


def test_same_seed_and_actions_give_the_same_observations_bit_for_bit():
    a, b = gym.make("vfi_teleop/PegTransfer-v0"), gym.make("vfi_teleop/PegTransfer-v0")
    acts = _actions(a, 25)
    r1, r2, r3 = _run(a, 7, acts), _run(b, 7, acts), _run(a, 7, acts)
    for x, y, z in zip(r1, r2, r3):
        for k in x:
            assert np.array_equal(x[k], y[k]) and np.array_equal(x[k], z[k]), k
    g1 = gym.make("vfi_teleop/Reach-v0").reset(seed=1)[0]["goal"]
    g2 = gym.make("vfi_teleop/Reach-v0").reset(seed=2)[0]["goal"]
    assert not np.array_equal(g1, g2)


@pytest.mark.parametrize("bad, why", [(np.zeros(5), "shape"), (np.full(3, np.nan), "finite"), ("abc", "numbers")])
def test_a_bad_action_is_a_value_error_naming_the_space_and_steps_nothing(bad, why):
    env = gym.make("vfi_teleop/PegTransfer-v0").unwrapped
    env.reset(seed=0)
    steps = env.session.steps
    with pytest.raises(ValueError, match=f"action.*{why}|{why}.*action") as exc:
        env.step(bad)
    assert "Box(" in str(exc.value)
    assert env.session.steps == steps


def test_vector_envs_sync_and_async_agree():
    outs = []
    for mode in ("sync", "async"):
        v = gym.make_vec("vfi_teleop/Reach-v0", num_envs=2, vectorization_mode=mode)
        obs, _ = v.reset(seed=3)
        acts = _actions(v, 5, seed=1)
        for a in acts:
            obs, r, term, trunc, info = v.step(a)
        outs.append((obs["tip_position"].copy(), r.copy()))
        v.close()
    assert outs[0][0].shape == (2, 2, 3)
    assert np.array_equal(outs[0][0], outs[1][0]) and np.array_equal(outs[0][1], outs[1][1])


def test_the_qp_layer_keeps_random_actions_out_of_the_vfis_and_the_unsafe_baseline_does_not():
    from app.learn.safety import random_violations

    safe = random_violations(episodes=3, steps=120, safe=True, seed=0)
    unsafe = random_violations(episodes=3, steps=120, safe=False, seed=0)
    vfis = ["shaft_shaft", "left_tip_board", "right_tip_board"]
    assert set(vfis) <= set(safe["worst"])
    for c in vfis:
        assert safe["worst"][c] <= 1e-6, (c, safe["worst"][c])
    assert unsafe["worst"]["left_tip_board"] > 1e-3  # the left tool goes > 1 mm into the board without the QP
    assert safe["steps"] == unsafe["steps"] == 360


def test_eq7_force_grows_when_the_qp_holds_the_tool_off_its_desired_pose():
    env = gym.make("vfi_teleop/PegTransfer-v0").unwrapped
    env.reset(seed=0)
    down = np.array([0.0, 0.0, -1.0], np.float32)
    for _ in range(40):
        obs, r, term, trunc, info = env.step(down)
    # the desired tip is 5 mm under the board top, the tip stays d_safe = 1 mm over it
    assert obs["constraint_distance"][1] >= -1e-6
    assert info["violation"]["left_tip_board"] <= 1e-6
    assert "left_tip_board" in info["active"]
    f = info["force"][0]
    assert f[2] == pytest.approx(350.0 * (0.005 + 0.001) / 0.5, rel=0.05)  # eta_f |t - t_d| / motion scale


def test_peg_transfer_counts_the_pegs_a_scripted_policy_reaches():
    env = gym.make("vfi_teleop/PegTransfer-v0", beta=0.5).unwrapped
    obs, info = env.reset(seed=0)
    total = 0.0
    for _ in range(400):
        d = obs["goal"][0] - obs["tip_position"][0]
        obs, r, term, trunc, info = env.step(np.clip(d / env.max_step, -1, 1).astype(np.float32))
        total += r
        if term:
            break
    assert info["pegs_reached"] == 4 and term and info["is_success"]


def test_human_rendering_opens_the_console_on_the_envs_own_session():
    """render_mode="human": a viser console serves the env's session; its snapshots follow the env's steps."""
    import httpx

    env = gym.make("vfi_teleop/Reach-v0", render_mode="human")
    try:
        env.reset(seed=3)
        env.step(env.action_space.sample())
        console = env.unwrapped._console
        assert httpx.get(console.url, timeout=30.0).status_code == 200
        steps = env.unwrapped.session.steps
        assert steps > 0 and console.loop.snapshot().steps == steps
        env.step(env.action_space.sample())
        assert console.loop.snapshot().steps > steps
    finally:
        env.close()
    assert env.unwrapped._console is None
