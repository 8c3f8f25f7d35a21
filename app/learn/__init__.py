"""Learning and studies: Gymnasium environments on the scenes, sweeps on Ray, LeRobot datasets.

Every part needs an optional extra (``pip install 'vfi-teleop[learn]'``, ``[sweep]``,
``[datasets]``); importing this package needs none of them. With gymnasium installed,
importing it registers the environments (``ENV_IDS``), so::

    import gymnasium, app.learn
    env = gymnasium.make("vfi_teleop/Reach-v0", scene="dvrk_peg_transfer")

or, without the import, ``gymnasium.make("app.learn:vfi_teleop/Reach-v0")``.
"""

from __future__ import annotations

ENV_IDS = {
    "vfi_teleop/Reach-v0": ("app.learn.envs:ReachEnv", 100),
    "vfi_teleop/PegTransfer-v0": ("app.learn.envs:PegTransferEnv", 400),
}
"""id -> (entry point, max_episode_steps at the default 20 Hz action rate: 5 s and 20 s)."""


def register_envs() -> None:
    """Register ``ENV_IDS`` with Gymnasium (once; a no-op without gymnasium)."""
    try:
        import gymnasium
    except ImportError:
        return
    for env_id, (entry, steps) in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry, max_episode_steps=steps)


register_envs()
