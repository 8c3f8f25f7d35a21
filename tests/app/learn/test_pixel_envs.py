"""The environments' image observations (obs_type "pixels", "pixels_agent_pos") and their
rgb_array: Gymnasium's checker, the same view at the size asked, agent_pos = the
dataset's observation.state, stereo, seeded determinism bit for bit, vectorised (sync and
spawned async), and bad input."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the [learn] extra (make test installs it)")
pytest.importorskip("moderngl", reason="the [render] extra (make test installs it)")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import app.learn  # noqa: E402,F401  (registers the ids)
from app.learn.features import columns  # noqa: E402

REACH = "vfi_teleop/Reach-v0"


def _actions(space, n, seed=5):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.0, 1.0, space.shape).astype(np.float32) for _ in range(n)]


def _images(env, seed, actions, key="endoscope"):
    obs, _ = env.reset(seed=seed)
    out = [obs[key]]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs[key])
    return out


@pytest.mark.parametrize("obs_type", ["pixels", "pixels_agent_pos"])
def test_image_envs_pass_gymnasiums_checker_and_render_the_endoscope(obs_type):
    env = gym.make(REACH, obs_type=obs_type, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    pixels = obs if obs_type == "pixels" else obs["pixels"]
    assert set(pixels) == {"endoscope"}
    img = pixels["endoscope"]
    assert img.shape == (168, 224, 3) and img.dtype == np.uint8  # 224 wide at the camera's 4:3
    assert np.array_equal(env.render(), img)  # rgb_array: the endoscope image of the same state
    env.close()


def test_a_smaller_image_is_the_same_view_at_the_size_asked():
    """The camera keeps its pose and field of view: the image at 320 x 240 is the 640 x 480 one
    (the scene's resolution) averaged over 2 x 2 pixels, within the edges' aliasing."""
    small, full = (gym.make(REACH, obs_type="pixels", image_size=size).unwrapped for size in ((320, 240), (640, 480)))
    x = small.reset(seed=2)[0]["endoscope"].astype(float)
    y = full.reset(seed=2)[0]["endoscope"].astype(float).reshape(240, 2, 320, 2, 3).mean(axis=(1, 3))
    assert x.shape == (240, 320, 3)
    assert 10 * np.log10(255.0 ** 2 / np.mean((x - y) ** 2)) >= 28.0  # 31.8 dB measured
    assert np.mean(np.abs(x - y)) < 2.0  # grey levels (0.8 measured)
    small.close()
    full.close()


def test_agent_pos_is_the_datasets_observation_state_of_the_same_instant():
    a, b = gym.make(REACH, obs_type="pixels_agent_pos").unwrapped, gym.make(REACH).unwrapped
    names = [n for n, _ in columns(a.session.period_layout, a.session.rig, a.scene)[0]]
    q = [i for i, n in enumerate(names) if ".q." in n]
    tip = [i for i, n in enumerate(names) if n.split(".")[-1] in ("x", "y", "z") and ".tip." in n]
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    for act in [None, *_actions(a.action_space, 3)]:
        if act is not None:
            oa, *_ = a.step(act)
            ob, *_ = b.step(act)
        assert a.observation_space["agent_pos"].shape == (len(names),) == oa["agent_pos"].shape
        assert np.array_equal(oa["agent_pos"][q], ob["joints"])
        assert np.array_equal(oa["agent_pos"][tip], ob["tip_position"].ravel())
    a.close()


def test_a_stereo_camera_gives_left_and_right_the_left_the_mono_cameras_image():
    mono = gym.make(REACH, obs_type="pixels", image_size=(160, 120)).unwrapped
    spec = mono.scene.camera.model_copy(update={"baseline": 0.005})
    stereo = gym.make(REACH, obs_type="pixels", image_size=(160, 120), camera=spec).unwrapped
    assert set(stereo.observation_space) == {"left", "right"}
    acts = _actions(mono.action_space, 2)
    left, right = _images(stereo, 4, acts, "left"), _images(stereo, 4, acts, "right")
    assert all(np.array_equal(x, y) for x, y in zip(left, _images(mono, 4, acts)))
    assert not np.array_equal(left[-1], right[-1])  # the right eye sees from 5 mm along +x
    mono.close()
    stereo.close()


def test_same_seed_and_actions_give_the_same_images_bit_for_bit():
    acts = _actions(gym.make(REACH).action_space, 6)
    runs = []
    for _ in range(2):
        env = gym.make(REACH, obs_type="pixels", image_size=(128, 96))
        runs.append(_images(env, 7, acts))
        env.close()
    assert all(np.array_equal(x, y) for x, y in zip(*runs))
    assert not np.array_equal(runs[0][0], runs[0][-1])  # the tools moved in the image


def test_vector_envs_sync_and_spawned_async_give_the_single_envs_images():
    kw = {"obs_type": "pixels_agent_pos", "image_size": (96, 72)}
    single = gym.make(REACH, **kw)
    acts = _actions(single.action_space, 3, seed=1)
    seeds = (3, 4)
    want = [_images(single, s, [a[k] for a in [np.stack([x, x]) for x in acts]], "pixels")[-1]["endoscope"]
            for k, s in enumerate(seeds)]
    for mode, extra in (("sync", {}), ("async", {"vector_kwargs": {"context": "spawn"}})):
        v = gym.make_vec(REACH, num_envs=2, vectorization_mode=mode, **extra, **kw)
        v.reset(seed=list(seeds))
        for a in acts:
            obs, *_ = v.step(np.stack([a, a]))
        assert obs["pixels"]["endoscope"].shape == (2, 72, 96, 3)
        assert all(np.array_equal(obs["pixels"]["endoscope"][k], want[k]) for k in range(2)), mode
        v.close()
    single.close()


def test_a_worker_forked_after_drawing_says_to_spawn_instead_of_hanging():
    from app.render.renderer import Renderer
    from app.sim.session import Session

    r = Renderer(Session.from_id("dvrk_peg_transfer").rig)  # this process has made a GL context (not by an env)
    v = gym.make_vec(REACH, num_envs=1, vectorization_mode="async", vector_kwargs={"context": "fork"},
                     obs_type="pixels", image_size=(64, 48))
    with pytest.raises(RuntimeError, match="spawn"):
        v.reset(seed=0)
    v.close(terminate=True)
    r.close()


@pytest.mark.parametrize("kwargs, why", [
    ({"obs_type": "rgb"}, "obs_type: one of 'state', 'pixels', 'pixels_agent_pos', got 'rgb'"),
    ({"obs_type": "pixels", "image_size": (0, 48)}, "image_size: .*1 to 4096, got \\(0, 48\\)"),
    ({"obs_type": "pixels", "image_size": "big"}, "image_size: .*got 'big'"),
    ({"obs_type": "pixels", "scene": "panda_laparoscopy"}, "scene 'panda_laparoscopy' declares no \\[camera\\]"),
    ({"render_mode": "rgb"}, "render_mode: one of \\['rgb_array', 'sketch', 'human'\\]"),
])
def test_bad_image_options_are_value_errors_listing_whats_allowed(kwargs, why):
    with pytest.raises(ValueError, match=why):
        gym.make(REACH, **kwargs)
