"""The vector envs: n vapo envs stepped in Rust threads with the GIL released (the local
tasks' in :mod:`vapo.local`), and ``make_vec``."""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.envs.registration import load_env_creator
from gymnasium.vector.utils import batch_space

from . import _core
from .env import checked_arguments, checked_seed, real_actions, spaces_of


class ThreadedVectorEnv(gym.vector.VectorEnv):
    """What the vector envs share: ``num_envs`` envs of a ``vapo._core`` vector class, stepped
    in parallel by its Rust threads with the GIL released, autoresetting as
    ``gymnasium.vector.SyncVectorEnv`` does (``AutoresetMode.NEXT_STEP``: an env whose episode
    ended is reset by the next ``step``, whose action for it is ignored). ``reset(seed=s)``
    seeds env i with ``s + i``."""

    def __init__(
        self,
        core: Any,
        single_observation_space: gym.spaces.Dict,
        single_action_space: gym.spaces.Box,
        seed: int | None,
    ) -> None:
        self._core = core
        self.num_envs = core.num_envs
        self.single_observation_space = single_observation_space
        self.single_action_space = single_action_space
        self.observation_space = batch_space(single_observation_space, self.num_envs)
        self.action_space = batch_space(single_action_space, self.num_envs)
        self._first_seed = checked_seed(seed)
        self._reset_once = False

    @property
    def threads(self) -> int:
        """The Rust threads that step the envs."""
        return self._core.threads

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Resets every env: env i from ``seed + i`` (an int), from ``seed[i]`` (a list),
        or (None) from the constructor's ``seed`` at the first reset, else from seeds drawn
        from the last given; returns the batched observations and infos. ``options`` is
        accepted and unused."""
        if seed is None:
            seed, self._first_seed = self._first_seed, None
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [checked_seed(seed + i) for i in range(self.num_envs)]
        else:
            seeds = [checked_seed(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs")
        super().reset(seed=seeds[0])
        observations = self._core.reset(seeds)
        self._reset_once = True
        return observations

    def step(
        self, actions: Sequence[Sequence[float]] | np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every env with its row of ``actions`` (num_envs, action_dim), resetting
        instead an env whose episode ended at the last step: batched ``(obs, rewards,
        terminated, truncated, infos)``."""
        if not self._reset_once:
            raise RuntimeError("step() before reset(): call reset() first")
        actions = real_actions(actions)
        if actions.ndim != 2:
            raise ValueError(
                f"bad action: expected shape ({self.num_envs}, action_dim), got {actions.shape}"
            )
        return self._core.step(actions)


def checked_num_envs(num_envs: Any) -> int:
    """A vector env's size: a whole number from 1."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a whole number from 1, got {num_envs!r}")
    return int(num_envs)


class VapoVectorEnv(ThreadedVectorEnv):
    """``num_envs`` envs of one config (see :class:`vapo.VapoEnv`), stepped in parallel by
    ``threads`` Rust threads (default: one per env, at most the machine's cores).

    It behaves as ``gymnasium.vector.SyncVectorEnv`` over the same envs does: ``reset(seed=s)``
    seeds env i with ``s + i``, and an env whose episode ended is reset by the next ``step``,
    whose action for it is ignored (``AutoresetMode.NEXT_STEP``). Infos hold ``success``,
    ``is_success``, ``clipped``, ``unreachable``, ``blocked`` of the envs that stepped and
    ``episode_seed`` of those that reset, each with its ``_key`` mask.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        task: str = "lift",
        objects: str = "seen",
        cameras: Iterable[str] = ("gripper",),
        seed: int | None = None,
        render_mode: str | None = None,
        threads: int | None = None,
        config_file: str | None = None,
        **config: Any,
    ) -> None:
        cameras = checked_arguments(render_mode, cameras)
        core = _core.VecEnv(
            checked_num_envs(num_envs), task, objects, cameras, config_file, config, threads
        )
        super().__init__(core, *spaces_of(core), seed)
        self.render_mode = render_mode
        self.task = task

    def render(self) -> tuple[np.ndarray, ...] | None:
        """The static camera's RGB image of each env, a tuple of (H, W, 3) uint8 arrays."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array'")
            return None
        return tuple(self._core.render_static())


def make_vec(num_envs: int, task: str = "lift", **kwargs: Any) -> gym.vector.VectorEnv:
    """``num_envs`` envs as one Gymnasium VectorEnv stepped in Rust threads. ``task`` is a
    task name, "lift", "drawer" or "play" (a :class:`VapoVectorEnv`), or a registered vapo
    id: ``vapo/Lift-v0`` and the other simulator ids (a :class:`VapoVectorEnv`),
    ``vapo/VapoLift-v0``, ``vapo/LocalSacLift-v0`` and the drawer's (a
    :class:`vapo.VapoLocalVectorEnv`, which needs ``static_model`` and, for VAPO,
    ``gripper_model``). ``kwargs`` go to the class: ``seed``, ``threads``, its other
    arguments and config keys."""
    if "/" not in task:
        return VapoVectorEnv(num_envs, task, **kwargs)
    spec = gym.registry.get(task) if task.startswith("vapo/") else None
    if spec is None or spec.vector_entry_point is None:
        known = ", ".join(sorted(i for i in gym.registry if i.startswith("vapo/")))
        raise ValueError(f"unknown task id {task!r}: the vapo ids are {known}")
    creator = load_env_creator(spec.vector_entry_point)
    return creator(num_envs=num_envs, **{**spec.kwargs, **kwargs})
