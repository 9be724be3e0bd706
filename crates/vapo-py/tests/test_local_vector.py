"""The local tasks' vector env: each env steps exactly as the single env from its seed, through
autoresets, its spaces are the single env's batched, and bad arguments are refused."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import vapo

PRETRAINED = Path(__file__).resolve().parents[3] / "assets" / "pretrained"
MODELS = {
    "static_model": str(PRETRAINED / "static_model"),
    "gripper_model": str(PRETRAINED / "gripper_model"),
}
# Short episodes, so that a few steps cover autoresets.
SHORT = {"task.max_policy_steps": 3}


def test_each_env_steps_exactly_as_the_single_env_from_its_seed_through_autoresets():
    n, steps, seed = 2, 8, 5
    envs = vapo.make_vec(n, "vapo/VapoLift-v0", **MODELS, **SHORT)
    singles = [gym.make("vapo/VapoLift-v0", **MODELS, **SHORT) for _ in range(n)]
    single = singles[0]
    assert isinstance(envs, vapo.VapoLocalVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space == batch_space(single.observation_space, n)
    assert envs.action_space == batch_space(single.action_space, n)

    obs, info = envs.reset(seed=seed)
    assert obs in envs.observation_space
    assert list(info["episode_seed"]) == [seed, seed + 1]
    for i, env in enumerate(singles):
        expected, expected_info = env.reset(seed=seed + i)
        for key in ("image", "state"):
            np.testing.assert_array_equal(obs[key][i], expected[key], err_msg=f"reset env {i}")
        assert info["failed_starts"][i] == expected_info["failed_starts"]
    assert not np.array_equal(obs["image"][0], obs["image"][1]), "the envs' scenes differ"

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, n, 5))
    ended = [False] * n
    autoresets = 0
    for t in range(steps):
        obs, rewards, terminated, truncated, info = envs.step(actions[t])
        for i, env in enumerate(singles):
            what = f"step {t} env {i}"
            if ended[i]:
                # NEXT_STEP: this step reset env i from its stream's next seed.
                expected, expected_info = env.reset()
                reward, flags, success = 0.0, (False, False), False
                assert info["_episode_seed"][i], what
                assert info["episode_seed"][i] == expected_info["episode_seed"], what
                assert info["failed_starts"][i] == expected_info["failed_starts"], what
                autoresets += 1
            else:
                expected, reward, *flags, expected_info = env.step(actions[t, i])
                success = expected_info["success"]
                assert info["_success"][i], what
            for key in ("image", "state"):
                np.testing.assert_array_equal(obs[key][i], expected[key], err_msg=what)
            assert rewards[i] == reward, what
            assert (terminated[i], truncated[i]) == tuple(flags), what
            assert info["success"][i] == success, what
            ended[i] = bool(terminated[i] or truncated[i])
    assert autoresets >= n, "the comparison should cover an autoreset of each env"


def test_gymnasium_make_vec_gives_the_threaded_local_vector_env():
    envs = gym.make_vec("vapo/LocalSacLift-v0", num_envs=2,
                        static_model=MODELS["static_model"], threads=1)
    assert isinstance(envs.unwrapped, vapo.VapoLocalVectorEnv)
    assert envs.unwrapped.threads == 1
    assert envs.observation_space["image"].shape == (2, 4, 64, 64)
    assert envs.observation_space["state"].shape == (2, 6)
    assert envs.action_space.shape == (2, 5)


def test_bad_arguments_and_actions_are_refused():
    with pytest.raises(ValueError, match="num_envs must be a whole number from 1"):
        vapo.make_vec(0, "vapo/VapoLift-v0", **MODELS)
    with pytest.raises(ValueError, match="unknown task id 'vapo/NoSuchTask-v0'"):
        vapo.make_vec(2, "vapo/NoSuchTask-v0", **MODELS)
    with pytest.raises(ValueError, match="unknown task id 'ALE/Pong-v5'"):
        vapo.make_vec(2, "ALE/Pong-v5")
    with pytest.raises(ValueError, match="unknown task 'CartPole-v1'"):
        vapo.make_vec(2, "CartPole-v1")
    with pytest.raises(ValueError, match="static_model is required"):
        vapo.make_vec(2, "vapo/VapoLift-v0")
    with pytest.raises(ValueError, match="gripper_model"):
        vapo.make_vec(2, "vapo/VapoLift-v0", static_model=MODELS["static_model"])
    with pytest.raises(ValueError, match="threads must be at least 1"):
        vapo.make_vec(2, "vapo/LocalSacLift-v0", static_model=MODELS["static_model"], threads=0)
    with pytest.raises(ValueError, match="static_model.*missing: holds no run.json"):
        vapo.make_vec(2, "vapo/LocalSacLift-v0", static_model=str(PRETRAINED / "missing"))
    envs = vapo.make_vec(2, "vapo/LocalSacLift-v0", static_model=MODELS["static_model"])
    with pytest.raises(RuntimeError, match="before reset"):
        envs.step(np.zeros((2, 5)))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="5 components"):
        envs.step(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="rows"):
        envs.step(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="seed must be"):
        envs.reset(seed=[0, -1])
