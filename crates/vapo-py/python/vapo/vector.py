"""The vector env: n vapo envs stepped in Rust threads with the GIL released."""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _core
from .env import checked_arguments, checked_seed, real_actions, spaces_of


class VapoVectorEnv(gym.vector.VectorEnv):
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
        self._core = _core.VecEnv(
            num_envs, task, objects, cameras, config_file, config, threads
        )
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = spaces_of(self._core)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = render_mode
        self._first_seed = seed
        self._reset_once = False
        self.task = task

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

    def render(self) -> tuple[np.ndarray, ...] | None:
        """The static camera's RGB image of each env, a tuple of (H, W, 3) uint8 arrays."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array'")
            return None
        return tuple(self._core.render_static())


def make_vec(
    num_envs: int,
    task: str = "lift",
    objects: str = "seen",
    cameras: Iterable[str] = ("gripper",),
    seed: int | None = None,
    threads: int | None = None,
    **config: Any,
) -> VapoVectorEnv:
    """``num_envs`` vapo envs as one Gymnasium VectorEnv (see :class:`VapoVectorEnv`)."""
    return VapoVectorEnv(num_envs, task, objects, cameras, seed, threads=threads, **config)
