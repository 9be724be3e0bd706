"""Python and the `vapo` command step the same env the same way: same seed and actions, same
observations (a SHA-256 over every observation's arrays)."""

import numpy as np

import vapo
from conftest import last_json, run_vapo


def rust_rollout(tmp_path, env, seed, actions):
    config, npy = tmp_path / "env.toml", tmp_path / "actions.npy"
    config.write_text(env.config_toml)
    np.save(npy, actions.astype(np.float64))
    return last_json(
        run_vapo("sim", "rollout", "--config", str(config), "--seed", str(seed),
                 "--actions", str(npy), "--json")
    )


def test_python_and_the_vapo_command_observe_the_same_lift_rollout(tmp_path):
    env = vapo.make("lift", cameras=("gripper", "static"), **{"scene.n_objects": 3})
    rng = np.random.default_rng(0)
    # float32, as a policy hands them to the env; the gripper opens until the last step
    actions = rng.uniform(-1, 1, size=(25, 5)).astype(np.float32)
    actions[:, 4] = 1.0
    actions[-1, 4] = -1.0
    python = vapo.rollout_digest(env, 7, actions)
    rust = rust_rollout(tmp_path, env, 7, actions)
    assert python == rust
    assert python["steps"] == 25 and python["terminated"]  # the close ends the lift
    other_seed = vapo.rollout_digest(env, 8, actions)
    assert other_seed["obs_sha256"] != python["obs_sha256"]


def test_python_and_the_vapo_command_agree_on_the_drawer_with_relative_actions(tmp_path):
    env = vapo.make("drawer", cameras=("gripper",), max_steps=20)
    actions = np.random.default_rng(1).uniform(-1, 1, size=(30, 7))
    python = vapo.rollout_digest(env, 3, actions)
    assert python == rust_rollout(tmp_path, env, 3, actions)
    assert python["steps"] == 20 and python["truncated"]
