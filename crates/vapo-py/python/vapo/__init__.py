"""vapo from Python: the simulator as Gymnasium envs, play data and labels as numpy arrays,
and the affordance detector of a training run.

    import vapo
    env = vapo.make("lift", cameras=("gripper",), seed=0)
    envs = vapo.make_vec(8, "lift")
    local = vapo.make_vec(2, "vapo/VapoLift-v0", static_model=RUN, gripper_model=RUN)
    episode = vapo.read_episode("out/play/episodes/episode_000000.npz")

The environments are registered with Gymnasium as ``vapo/Lift-v0``, ``vapo/Drawer-v0`` and
``vapo/Play-v0`` (``gymnasium.make("vapo/Lift-v0")``), and the local tasks VAPO and local-SAC
learn as ``vapo/VapoLift-v0``, ``vapo/LocalSacLift-v0``, ``vapo/VapoDrawer-v0`` and
``vapo/LocalSacDrawer-v0`` (``gymnasium.make("vapo/VapoLift-v0", static_model=RUN,
gripper_model=RUN)``). See docs/python.md.
"""

import gymnasium as _gym

from . import _core
from .data import AffordanceDetector, read_episode, read_labels
from .env import VapoEnv, env_config, make, rollout_digest
from .local import VapoLocalEnv, VapoLocalVectorEnv, local_rollout_digest, periodic_eval_seed
from .vector import VapoVectorEnv, make_vec

__version__ = _core.__version__

__all__ = [
    "AffordanceDetector",
    "VapoEnv",
    "VapoLocalEnv",
    "VapoLocalVectorEnv",
    "VapoVectorEnv",
    "env_config",
    "make",
    "make_vec",
    "periodic_eval_seed",
    "read_episode",
    "local_rollout_digest",
    "read_labels",
    "rollout_digest",
]

for _task in ("lift", "drawer", "play"):
    _id = f"vapo/{_task.capitalize()}-v0"
    if _id not in _gym.registry:
        _gym.register(
            _id,
            entry_point="vapo.env:VapoEnv",
            kwargs={"task": _task},
            vector_entry_point="vapo.vector:VapoVectorEnv",
        )

for _method, _name in (("vapo", "Vapo"), ("local-sac", "LocalSac")):
    for _task in ("lift", "drawer"):
        _id = f"vapo/{_name}{_task.capitalize()}-v0"
        if _id not in _gym.registry:
            _gym.register(
                _id,
                entry_point="vapo.local:VapoLocalEnv",
                kwargs={"method": _method, "task": _task},
                vector_entry_point="vapo.local:VapoLocalVectorEnv",
            )
