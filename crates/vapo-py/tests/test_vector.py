"""The vector env: Gymnasium's vector conventions, checked against SyncVectorEnv over the same
envs, and thread counts that do not change results."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import vapo

KW = {"task": "lift", "cameras": ("gripper",), "scene.n_objects": 2, "max_steps": 6}


def random_actions(space, steps, seed):
    """Actions that close the gripper now and then, so episodes end and envs autoreset."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(steps, *space.shape)).astype(np.float32)
    actions[..., -1] = np.where(rng.random(actions.shape[:-1]) < 0.15, -1.0, 1.0)
    return actions


def assert_same(a, b, what):
    if isinstance(a, dict):
        assert sorted(a) == sorted(b), what
        for key in a:
            assert_same(a[key], b[key], f"{what}[{key}]")
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=what)


def test_spaces_are_the_single_spaces_batched_and_the_autoreset_mode_is_next_step():
    envs = vapo.make_vec(3, **KW)
    single = vapo.make(**KW)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space == batch_space(single.observation_space, 3)
    assert envs.action_space == batch_space(single.action_space, 3)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = envs.reset(seed=4)
    assert obs in envs.observation_space
    assert list(info["episode_seed"]) == [4, 5, 6]


def test_the_vector_env_steps_exactly_as_sync_vector_env_over_the_same_envs():
    n, steps = 3, 40
    ours = vapo.make_vec(n, **KW)
    reference = gym.vector.SyncVectorEnv([lambda: vapo.make(**KW) for _ in range(n)])
    actions = random_actions(ours.action_space, steps, 0)
    assert_same(ours.reset(seed=10)[0], reference.reset(seed=10)[0], "reset")
    ends = 0
    for t in range(steps):
        mine = ours.step(actions[t])
        theirs = reference.step(actions[t])
        for name, a, b in zip(("obs", "reward", "terminated", "truncated"), mine, theirs):
            assert_same(a, b, f"step {t} {name}")
        for key in ("success", "_success"):
            np.testing.assert_array_equal(mine[4].get(key, np.zeros(n, bool)),
                                          theirs[4].get(key, np.zeros(n, bool)),
                                          err_msg=f"step {t} info[{key}]")
        ends += int(np.sum(mine[2] | mine[3]))
    assert ends >= 3, "the comparison should cover autoresets"


def test_the_thread_count_does_not_change_what_the_envs_observe():
    actions = random_actions(vapo.make(**KW).action_space, 15, 1)
    runs = []
    for threads in (1, 4):
        envs = vapo.make_vec(4, threads=threads, **KW)
        assert envs.threads == threads
        trace = [envs.reset(seed=0)[0]]
        batch = np.repeat(actions[:, None, :], 4, axis=1)
        trace += [envs.step(batch[t])[0] for t in range(len(actions))]
        runs.append(trace)
    for t, (a, b) in enumerate(zip(*runs)):
        assert_same(a, b, f"step {t}")


def test_a_bad_action_in_any_row_is_refused_before_any_env_moves():
    envs = vapo.make_vec(2, **KW)
    obs, _ = envs.reset(seed=0)
    bad = np.zeros((2, 5))
    bad[:, 4] = 1.0
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        envs.step(bad)
    with pytest.raises(ValueError, match="rows"):
        envs.step(np.zeros((3, 5)))
    good = bad.copy()
    good[1, 0] = 0.0
    stepped, *_ = envs.step(good)
    single = vapo.make(**KW)
    single.reset(seed=1)
    expected, *_ = single.step(good[1])
    assert_same(stepped["robot_state"][1], expected["robot_state"], "env 1 after one step")


def test_gymnasium_make_vec_uses_the_threaded_vector_env():
    envs = gym.make_vec("vapo/Lift-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, vapo.VapoVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs["rgb_gripper"].shape == (2, 64, 64, 3)
    drawer = vapo.make_vec(2, "vapo/Drawer-v0")
    assert isinstance(drawer, vapo.VapoVectorEnv) and drawer.task == "drawer"


def test_a_step_before_reset_is_a_runtime_error_and_bad_seeds_value_errors():
    envs = vapo.make_vec(2, "lift")
    with pytest.raises(RuntimeError, match="before reset"):
        envs.step(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="seed must be"):
        envs.reset(seed=[0, -1])
    with pytest.raises(ValueError, match="seed must be"):
        envs.reset(seed=-5)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        envs.step(np.zeros((2, 5), dtype=np.complex64))
    envs.step(np.zeros((2, 5)))
