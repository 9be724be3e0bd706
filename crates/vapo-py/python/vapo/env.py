"""The single env: a ``gymnasium.Env`` over ``vapo._core.Env``."""

from __future__ import annotations

import hashlib
from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np

from . import _core


def checked_arguments(render_mode: str | None, cameras: Iterable[str]) -> list[str]:
    """Refuses an unknown render mode and a camera named twice; the camera names as a list
    (one name alone too)."""
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
    names = [cameras] if isinstance(cameras, str) else list(cameras)
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ValueError(f"cameras names {', '.join(map(repr, twice))} more than once: {names}")
    return names


def checked_seed(seed: Any) -> int | None:
    """A reset seed: None or a whole number from 0 (Rust seeds are unsigned)."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be None or a whole number from 0, got {seed!r}")
    if seed < 0 or seed >= 2**64:
        raise ValueError(f"seed must be from 0 to 2**64 - 1, got {seed}")
    return int(seed)


def real_actions(actions: Any) -> np.ndarray:
    """``actions`` as float64; complex, boolean or non-numeric arrays are refused rather than
    cast (a cast would drop the imaginary part, or read True as 1)."""
    array = np.asarray(actions)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"bad action: expected real numbers, got dtype {array.dtype}")
    return array.astype(np.float64, copy=False)


def spaces_of(core: Any) -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """The observation and action spaces the Rust env describes."""
    described = core.spaces()
    observation = gym.spaces.Dict(
        {
            name: gym.spaces.Box(
                np.broadcast_to(np.asarray(low, dtype=dtype), shape),
                np.broadcast_to(np.asarray(high, dtype=dtype), shape),
                dtype=np.dtype(dtype),
            )
            for name, shape, dtype, low, high in described["observation"]
        }
    )
    action = gym.spaces.Box(
        np.asarray(described["action_low"], dtype=np.float32),
        np.asarray(described["action_high"], dtype=np.float32),
        dtype=np.float32,
    )
    return observation, action


class VapoEnv(gym.Env):
    """A vapo task as a Gymnasium env.

    Observations are a Dict: ``rgb_<camera>`` (H, W, 3) uint8 and ``depth_<camera>`` (H, W)
    float32 metres for each camera in ``cameras`` ("gripper", "static"), and ``robot_state``
    (16,) float32: tcp_pos (3), tcp_quat_xyzw (4), gripper_width, gripper_closed, joints (7).
    The action is a Box of the env's action mode: pickup (5-D, the lift task's default),
    relative (7-D, drawer) or absolute (play); ``action_mode="relative"`` picks another.
    Reward is 1 on success, else 0; ``info["success"]`` (and ``info["is_success"]``, which
    Stable-Baselines3 logs) says so. ``reset(seed=s)`` builds the scene ``vapo`` commands
    build with ``--seed s``; later unseeded resets draw their seeds from ``s``. ``seed`` here
    is used by the first reset that is given none. Any further keyword is an env config key,
    as ``--set`` takes it: ``max_steps=50``, ``scene={"n_objects": 3}`` or
    ``**{"physics.solver_iterations": 8}``; ``config_file`` is a TOML file read first.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        task: str = "lift",
        objects: str = "seen",
        cameras: Iterable[str] = ("gripper",),
        seed: int | None = None,
        render_mode: str | None = None,
        config_file: str | None = None,
        **config: Any,
    ) -> None:
        cameras = checked_arguments(render_mode, cameras)
        self._core = _core.Env(task, objects, cameras, config_file, config)
        self.observation_space, self.action_space = spaces_of(self._core)
        self.render_mode = render_mode
        self._first_seed = seed
        self.task = task

    @property
    def config_toml(self) -> str:
        """The resolved env config as TOML (``vapo ... --config FILE`` reads it)."""
        return self._core.config_toml()

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Starts an episode: the scene of episode seed ``seed`` (None: the constructor's
        ``seed`` at the first reset, else one drawn from the last seed given); returns the
        observation and an info dict. ``options`` is accepted and unused."""
        seed = checked_seed(seed)
        if seed is None:
            seed, self._first_seed = self._first_seed, None
        super().reset(seed=seed)
        return self._core.reset(seed)

    def step(
        self, action: Sequence[float] | np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One control step of ``action`` (clipped to the action space):
        ``(obs, reward, terminated, truncated, info)``."""
        return self._core.step(real_actions(action))

    def render(self) -> np.ndarray | None:
        """The static camera's RGB image (H, W, 3) uint8 with ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array'")
            return None
        return self._core.render_static()

    def camera_calibration(self, camera: str = "static") -> dict:
        """``cameras.json``-style calibration (K, world_T_cam, near, far, width, height); the
        gripper camera's is at the current TCP pose."""
        import json

        return json.loads(self._core.calibration_json(camera))


def make(
    task: str = "lift",
    objects: str = "seen",
    cameras: Iterable[str] = ("gripper",),
    seed: int | None = None,
    **config: Any,
) -> gym.Env:
    """A vapo env (see :class:`VapoEnv`), unwrapped: episodes end at ``max_steps`` inside the
    env (``gymnasium.make("vapo/Lift-v0")`` gives the same env in Gymnasium's wrappers)."""
    return VapoEnv(task, objects, cameras, seed, **config)


def env_config(
    task: str = "lift",
    objects: str = "seen",
    cameras: Iterable[str] = ("gripper",),
    config_file: str | None = None,
    **config: Any,
) -> str:
    """The env config ``make`` would build from these arguments, as TOML."""
    return _core.env_config(task, objects, checked_arguments(None, cameras), config_file, config)


def obs_digest_update(hasher: Any, obs: dict) -> None:
    """Feeds one observation to a hash: its arrays in name order, as little-endian bytes."""
    for name in sorted(obs):
        array = np.ascontiguousarray(obs[name])
        hasher.update(array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes())


def rollout_digest(env: gym.Env, seed: int, actions: Any) -> dict:
    """Resets ``env`` with ``seed``, steps through ``actions`` (steps, action_dim) until they
    run out or the episode ends, and hashes every observation: the figures
    ``vapo sim rollout --seed SEED --actions A.npy --json`` prints for the same env config."""
    hasher = hashlib.sha256()
    obs, _ = env.reset(seed=seed)
    obs_digest_update(hasher, obs)
    rewards, terminated, truncated = [], False, False
    for action in np.asarray(actions):
        obs, reward, terminated, truncated, _ = env.step(action)
        obs_digest_update(hasher, obs)
        rewards.append(float(reward))
        if terminated or truncated:
            break
    return {
        "steps": len(rewards),
        "obs_sha256": hasher.hexdigest(),
        "rewards": rewards,
        "terminated": bool(terminated),
        "truncated": bool(truncated),
    }
