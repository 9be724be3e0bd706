"""The single env: Gymnasium's checker, spaces, seeding, config keys, errors, rendering."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vapo


@pytest.mark.parametrize(
    "task, cameras, action_dim",
    [("lift", ("gripper",), 5), ("drawer", ("gripper", "static"), 7), ("play", ("static",), 7)],
)
def test_gymnasium_check_env_passes_for_each_task(task, cameras, action_dim):
    # Through gymnasium.make, so that the checker also finds the spec (and the other render
    # modes); it checks the env itself, unwrapped.
    env = gym.make(f"vapo/{task.capitalize()}-v0", cameras=cameras, render_mode="rgb_array",
                   **{"scene.n_objects": 2}).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=False)
    assert env.action_space.shape == (action_dim,)
    for camera in cameras:
        assert env.observation_space[f"rgb_{camera}"].dtype == np.uint8
        assert env.observation_space[f"depth_{camera}"].dtype == np.float32
    messages = [str(w.message) for w in caught]
    # The absolute (play) action is a pose in the workspace box, not a [-1, 1] box.
    if task != "play":
        assert messages == [], messages


def test_observation_keys_follow_the_cameras_and_the_robot_state_is_the_tcp():
    env = vapo.make("lift", cameras=("gripper", "static"))
    obs, info = env.reset(seed=3)
    assert sorted(obs) == ["depth_gripper", "depth_static", "rgb_gripper", "rgb_static", "robot_state"]
    assert obs["rgb_static"].shape == (200, 200, 3) and obs["rgb_gripper"].shape == (64, 64, 3)
    assert obs["depth_gripper"].shape == (64, 64)
    assert obs in env.observation_space
    state = obs["robot_state"]
    assert state.shape == (16,)
    assert np.isclose(np.linalg.norm(state[3:7]), 1.0, atol=1e-5)  # tcp quaternion
    assert state[8] == 0.0  # gripper open at reset
    assert info["episode_seed"] == 3
    only_state = vapo.make("lift", cameras=())
    assert sorted(only_state.reset(seed=3)[0]) == ["robot_state"]


def test_the_same_seed_gives_the_same_episode_and_unseeded_resets_continue_from_it():
    a, b = vapo.make("lift"), vapo.make("lift")
    first_a, _ = a.reset(seed=11)
    first_b, _ = b.reset(seed=11)
    for key in first_a:
        np.testing.assert_array_equal(first_a[key], first_b[key])
    second_a, info_a = a.reset()
    second_b, info_b = b.reset()
    assert info_a["episode_seed"] == info_b["episode_seed"] != 11
    np.testing.assert_array_equal(second_a["rgb_gripper"], second_b["rgb_gripper"])
    assert not np.array_equal(first_a["rgb_gripper"], second_a["rgb_gripper"])
    # seed= in make is the first reset's seed
    c = vapo.make("lift", seed=11)
    np.testing.assert_array_equal(c.reset()[0]["rgb_gripper"], first_a["rgb_gripper"])


def test_config_keys_are_those_of_set_and_an_unknown_key_is_a_value_error():
    env = vapo.make("lift", max_steps=3, scene={"n_objects": 2}, **{"physics.solver_iterations": 8})
    toml = env.config_toml
    assert "max_steps = 3" in toml and "n_objects = 2" in toml and "solver_iterations = 8" in toml
    env.reset(seed=0)
    open_gripper = np.array([0, 0, 0, 0, 1], dtype=np.float32)
    results = [env.step(open_gripper) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]  # truncated at max_steps
    with pytest.raises(ValueError, match="n_objetcs"):
        vapo.make("lift", **{"scene.n_objetcs": 2})
    with pytest.raises(ValueError, match="unknown task 'lfit'"):
        vapo.make("lfit")
    with pytest.raises(ValueError, match="unknown camera 'side'"):
        vapo.make("lift", cameras=("side",))
    with pytest.raises(ValueError, match="config key 'max_steps'"):
        vapo.make("lift", max_steps=object())
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        vapo.make("lift", config_file="/nonexistent/missing.toml")


def test_bad_actions_are_value_errors_and_steps_out_of_turn_runtime_errors():
    env = vapo.make("lift", max_steps=2)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(5))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match="\\[-1, 1\\]"):
        env.step(np.array([2.0, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match="5 components, got 7"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="1-D"):
        env.step(np.zeros((1, 5)))
    with pytest.raises(ValueError, match="real numbers, got dtype complex128"):
        env.step(np.array([0, 0, 0, 0, 1.0 + 0.5j]))
    with pytest.raises(ValueError, match="real numbers"):
        env.step(["0", "0", "0", "0", "1"])
    env.step(np.array([0, 0, 0, 0, 1.0]))
    env.step(np.array([0, 0, 0, 0, 1.0]))
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step(np.array([0, 0, 0, 0, 1.0]))


def test_the_relative_mode_is_chosen_by_config_and_the_lift_reports_success_in_info():
    env = vapo.make("lift", action_mode="relative")
    assert env.action_space.shape == (7,)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
    # closing on nothing: the scripted lift runs and fails
    assert terminated and reward == 0.0 and info["success"] is False
    assert info["is_success"] is False and info["lifted_object"] is None


def test_render_is_the_static_camera_and_gymnasium_make_finds_the_registered_envs():
    env = vapo.make("lift", cameras=("static",), render_mode="rgb_array")
    obs, _ = env.reset(seed=2)
    frame = env.render()
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, obs["rgb_static"])
    registered = gym.make("vapo/Drawer-v0", cameras=("gripper",))
    assert registered.unwrapped.task == "drawer"
    assert registered.action_space.shape == (7,)


def test_bad_seeds_and_a_camera_named_twice_are_value_errors():
    env = vapo.make("lift")
    for seed in (-1, 2**64, 1.5, "3", True):
        with pytest.raises(ValueError, match="seed must be"):
            env.reset(seed=seed)
    env.reset(seed=2**64 - 1)
    with pytest.raises(ValueError, match="'gripper' more than once"):
        vapo.make("lift", cameras=("gripper", "gripper"))
    with pytest.raises(ValueError, match="more than once"):
        vapo.make_vec(2, "lift", cameras=("static", "gripper", "static"))
