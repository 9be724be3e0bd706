"""The local task VAPO and local-SAC learn, as a ``gymnasium.Env`` over ``vapo._core.LocalEnv``:
a reset detects a target with the static affordance model and runs the model-based approach;
a step is one local-policy step. ``VapoLocalVectorEnv`` steps n of them in Rust threads."""

from __future__ import annotations

import hashlib
import json
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from . import _core
from .env import checked_seed, real_actions
from .vector import ThreadedVectorEnv, checked_num_envs


def local_settings(
    method: str,
    task: str,
    static_model: str | None,
    gripper_model: str | None,
    objects: str | None,
    config_file: str | None,
    config: dict[str, Any],
) -> Any:
    """The resolved settings of :class:`VapoLocalEnv`'s arguments, which every env built from
    them shares (``vapo._core.LocalSettings``); a local task needs ``static_model``."""
    if static_model is None:
        raise ValueError("static_model is required: a vapo train-affordance run folder")
    return _core.LocalSettings(
        method, task, static_model, gripper_model, objects, config_file, config
    )


def local_spaces(core: Any) -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """The observation and action spaces of one local task as the Rust env describes them."""
    spaces = core.spaces()
    side = spaces["image_size"]
    observation = gym.spaces.Dict(
        {
            "image": gym.spaces.Box(
                0, 255, (spaces["image_channels"], side, side), dtype=np.uint8
            ),
            "state": gym.spaces.Box(-np.inf, np.inf, (spaces["state_dim"],), dtype=np.float32),
        }
    )
    action = gym.spaces.Box(-1.0, 1.0, (spaces["action_dim"],), dtype=np.float32)
    return observation, action


class VapoLocalEnv(gym.Env):
    """VAPO's local task (``method="vapo"``) or the local-SAC baseline's (``"local-sac"``) on
    the lift (``task="lift"``, ``objects`` its selection) or the drawer.

    Observations are what vapo's own learner sees: ``image``, uint8 (C, 64, 64) channels of
    the gripper camera (RGB, depth quantised to 0..255 over the camera's range, and for VAPO
    the gripper model's mask as 0 or 255), and ``state``, float32 (the robot values, and for
    VAPO the distance to the target). The action is the local policy's in [-1, 1]: the
    continuous components (4 for the lift, 6 for the drawer) then the gripper (> 0 open).
    The reward is the configured one (``vapo train-policy``'s, keys of its ``--set`` as
    keyword arguments, e.g. ``**{"task.reward.potential": False}``). ``info`` holds
    ``success`` (and SB3's ``is_success``); a reset's ``failed_starts`` counts the scenes
    whose approach failed before this one started.

    ``reset(seed=s)`` starts the episode vapo's training loop starts from the same episode
    seed; later unseeded resets draw their seeds from ``s`` as :class:`vapo.VapoEnv`'s do.
    Resets and steps release the GIL; the models run on the CPU.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        method: str = "vapo",
        task: str = "lift",
        static_model: str | None = None,
        gripper_model: str | None = None,
        objects: str | None = None,
        seed: int | None = None,
        config_file: str | None = None,
        **config: Any,
    ) -> None:
        self._settings = local_settings(
            method, task, static_model, gripper_model, objects, config_file, config
        )
        self._core = _core.LocalEnv(self._settings)
        self.observation_space, self.action_space = local_spaces(self._core)
        self.method, self.task = method, task
        self._first_seed = checked_seed(seed)

    @property
    def config_toml(self) -> str:
        """The resolved settings as TOML (what ``vapo train-policy --config`` reads)."""
        return self._settings.config_toml()

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Starts an episode from episode seed ``seed`` (None: the constructor's ``seed`` at
        the first reset, else one drawn from the last seed given): detects a target with the
        static model and runs the approach to it; returns the observation and an info dict
        (``episode_seed``; ``failed_starts``: the scenes whose approach failed before this
        one). ``options`` is accepted and unused."""
        seed = checked_seed(seed)
        if seed is None:
            seed, self._first_seed = self._first_seed, None
        super().reset(seed=seed)
        return self._core.reset(seed)

    def step(
        self, action: Sequence[float] | np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One local-policy step of ``action`` in [-1, 1]: ``(obs, reward, terminated,
        truncated, info)``."""
        return self._core.step(real_actions(action))

    def evaluate(
        self,
        policy: Callable[[dict[str, np.ndarray]], Any],
        *,
        seed: int,
        objects: str | None = None,
        episodes: int | None = None,
    ) -> dict[str, Any]:
        """vapo's deterministic evaluation protocol with ``policy`` acting: a callable from one
        observation dict to one action, e.g. ``lambda obs: model.predict(obs,
        deterministic=True)[0]`` for Stable-Baselines3. The lift: every object of
        ``objects`` (default: this env's selection) is the target in turn, ``episodes`` times
        each in a scene of its own, approaching the static camera's centre nearest to it; the
        drawer: ``episodes`` scenes, approaching the most robust centre (default: the periodic
        evaluation's count, ``eval_episodes_per_object``). The scenes come from ``seed``
        alone, so two learners evaluated with one seed see the same scenes;
        :func:`periodic_eval_seed` gives those of a vapo run's periodic evaluations.

        Returns ``vapo eval --json``'s report (``episodes``, ``successes``,
        ``success_rate``, ``approach_failures``, ``objects_lifted``, ``per_object``) with
        ``"episode_records"``: one dict per episode (the columns of ``vapo eval
        --episodes-csv``). Ends the running episode, if any; an exception ``policy`` raises
        stops the evaluation and propagates."""

        def predict(obs: dict[str, np.ndarray]) -> np.ndarray:
            return np.asarray(policy(obs), dtype=np.float64).reshape(-1)

        if episodes is not None and (not isinstance(episodes, int) or episodes < 1):
            raise ValueError(f"episodes must be a positive int, got {episodes!r}")
        scene_seed = checked_seed(seed)
        if scene_seed is None:
            raise ValueError("seed is required: the evaluation's scenes come from it")
        report, records = self._core.evaluate(predict, scene_seed, objects, episodes)
        return {**json.loads(report), "episode_records": json.loads(records)}


def periodic_eval_seed(run_seed: int, index: int) -> int:
    """The scene seed of periodic evaluation ``index`` (0, 1, ...) of a vapo run seeded
    ``run_seed`` (``vapo train-policy --seed``), for :meth:`VapoLocalEnv.evaluate`: another
    learner evaluated with it sees that run's evaluation scenes."""
    return _core.periodic_eval_seed(checked_seed(run_seed), int(index))


class VapoLocalVectorEnv(ThreadedVectorEnv):
    """``num_envs`` local tasks of one config (the arguments of :class:`VapoLocalEnv`), each
    with its own models, stepped in parallel by ``threads`` Rust threads (default: one per
    env, at most the machine's cores) with the GIL released. Each thread runs its env's
    models on one libtorch thread: building the vector env sets libtorch's default intra-op
    thread count, which is process-wide, to 1, so threads that first run torch afterwards
    start with 1 too (the calling thread keeps its count).

    Env i steps exactly as a :class:`VapoLocalEnv` of the same arguments would:
    ``reset(seed=s)`` starts env i from episode seed ``s + i``, and an env whose episode
    ended is reset by the next ``step`` from the next seed of its stream, the step's action
    for it ignored (``AutoresetMode.NEXT_STEP``). Infos hold ``success`` and ``is_success``
    of the envs that stepped and ``episode_seed`` and ``failed_starts`` of those that reset,
    each with its ``_key`` mask.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        method: str = "vapo",
        task: str = "lift",
        static_model: str | None = None,
        gripper_model: str | None = None,
        objects: str | None = None,
        seed: int | None = None,
        threads: int | None = None,
        config_file: str | None = None,
        **config: Any,
    ) -> None:
        self._settings = local_settings(
            method, task, static_model, gripper_model, objects, config_file, config
        )
        core = _core.LocalVecEnv(checked_num_envs(num_envs), self._settings, threads)
        super().__init__(core, *local_spaces(core), seed)
        self.method, self.task = method, task

    @property
    def config_toml(self) -> str:
        """The resolved settings of every env as TOML (what ``vapo train-policy --config``
        reads)."""
        return self._settings.config_toml()


def local_rollout_digest(env: VapoLocalEnv, seed: int, actions: Any) -> dict:
    """Resets ``env`` with ``seed``, steps through ``actions`` until the episode ends, and
    returns ``{"sha256", "steps"}`` over every observation's image bytes and float32 state
    and every reward (float64), as ``vapo._core.LocalEnv.rollout_digest`` computes it in
    Rust on the same env settings."""
    hasher = hashlib.sha256()

    def add(obs):
        hasher.update(np.ascontiguousarray(obs["image"], dtype=np.uint8).tobytes())
        hasher.update(np.asarray(obs["state"], dtype="<f4").tobytes())

    obs, _ = env.reset(seed=seed)
    add(obs)
    steps = 0
    for action in np.asarray(actions, dtype=np.float64):
        obs, reward, terminated, truncated, _ = env.step(action)
        add(obs)
        hasher.update(np.float64(reward).astype("<f8").tobytes())
        steps += 1
        if terminated or truncated:
            break
    return {"sha256": hasher.hexdigest(), "steps": steps}
