"""The local tasks: Gymnasium's checker passes, the observation and reward are vapo's own, the
Python env steps exactly as the Rust loop does from the same episode seed, and bad use is
refused."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vapo

PRETRAINED = Path(__file__).resolve().parents[3] / "assets" / "pretrained"
MODELS = {
    "static_model": str(PRETRAINED / "static_model"),
    "gripper_model": str(PRETRAINED / "gripper_model"),
}


def test_the_registered_local_tasks_pass_gymnasium_s_checker_with_vapo_s_observation():
    for env_id, channels, state_dim, action_dim in [
        ("vapo/VapoLift-v0", 5, 7, 5),
        ("vapo/LocalSacLift-v0", 4, 6, 5),
    ]:
        env = gym.make(env_id, **MODELS).unwrapped
        assert env.observation_space["image"].shape == (channels, 64, 64)
        assert env.observation_space["state"].shape == (state_dim,)
        assert env.action_space.shape == (action_dim,)
        check_env(env, skip_render_check=True)
    # The preset's reward, as vapo train-policy's.
    assert "potential = true" in gym.make("vapo/VapoLift-v0", **MODELS).unwrapped.config_toml


def test_the_python_env_steps_exactly_as_the_rust_loop_from_the_same_seed():
    env = vapo.VapoLocalEnv("vapo", "lift", objects="seen", **MODELS)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(12, 5))
    python = vapo.local_rollout_digest(env, 7, actions)
    rust = env._core.rollout_digest(7, actions)
    assert (python["sha256"], python["steps"]) == rust
    again = vapo.local_rollout_digest(env, 7, actions)
    assert again == python
    other = vapo.local_rollout_digest(env, 8, actions)
    assert other["sha256"] != python["sha256"]


def test_the_mask_is_vapo_s_alone_and_the_affordance_reward_pays_vapo_only():
    vapo_env = vapo.VapoLocalEnv("vapo", "lift", **MODELS)
    local = vapo.VapoLocalEnv("local-sac", "lift", **MODELS)
    obs_v, _ = vapo_env.reset(seed=3)
    obs_l, _ = local.reset(seed=3)
    # The same scene and hand-over: the same RGB-D, and VAPO's mask channel of 0 and 255.
    assert np.array_equal(obs_v["image"][:4], obs_l["image"])
    assert set(np.unique(obs_v["image"][4])) <= {0, 255}
    assert np.array_equal(obs_v["state"][:6], obs_l["state"])
    move = np.array([0.0, 0.0, -0.5, 0.0, 1.0])
    _, reward_l, *_ = local.step(move)
    _, reward_v, *_ = vapo_env.step(move)
    assert reward_l == 0.0
    assert reward_v != 0.0


def test_bad_use_is_refused():
    with pytest.raises(ValueError, match="static_model is required"):
        vapo.VapoLocalEnv("vapo", "lift")
    with pytest.raises(ValueError, match="gripper_model"):
        vapo.VapoLocalEnv("vapo", "lift", static_model=MODELS["static_model"])
    with pytest.raises(ValueError, match="unknown field"):
        vapo.VapoLocalEnv("local-sac", "lift", static_model=MODELS["static_model"], **{"sac.no_such_key": 1})
    env = vapo.VapoLocalEnv("local-sac", "lift", static_model=MODELS["static_model"])
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(5))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="5 components"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match="real numbers"):
        env.step(np.zeros(5, dtype=complex))
    with pytest.raises(ValueError, match="seed must be"):
        env.reset(seed=-1)


def test_evaluate_runs_vapo_s_protocol_with_a_python_policy_repeatably():
    env = gym.make(
        "vapo/VapoLift-v0", **MODELS, **{"task.max_policy_steps": 6}
    ).unwrapped
    seen = []

    def policy(obs):
        assert obs["image"].shape == (5, 64, 64) and obs["image"].dtype == np.uint8
        assert obs["state"].shape == (7,) and obs["state"].dtype == np.float32
        seen.append(obs["state"].copy())
        # Down for three steps, then close (the pickup action lifts and ends the episode).
        return [0.0, 0.0, -1.0, 0.0, 1.0 if len(seen) % 4 else -1.0]

    run = lambda seed: env.evaluate(policy, seed=seed, objects="hammer_1,marker", episodes=2)
    report = run(5)
    assert report["episodes"] == 4
    assert [r["name"] for r in report["per_object"]] == ["hammer_1", "marker"]
    records = report["episode_records"]
    assert [r["target"] for r in records] == ["hammer_1"] * 2 + ["marker"] * 2
    assert [r["done"] for r in records] == [1, 2, 3, 4]
    ends = [r["end"] for r in records]
    assert ends.count("success") == report["successes"]
    assert ends.count("no-approach") == report["approach_failures"]
    # The policy acted once a step of every episode that had a policy.
    assert len(seen) == sum(r["steps"] for r in records)
    assert run(5) == report
    other = run(6)
    assert [r["scene_seed"] for r in other["episode_records"]] != [
        r["scene_seed"] for r in records
    ]
    # By default each object gets the periodic evaluation's count (the preset's 2).
    default = env.evaluate(policy, seed=5, objects="marker")
    assert default["episodes"] == 2
    assert vapo.periodic_eval_seed(0, 0) != vapo.periodic_eval_seed(0, 1)
    assert vapo.periodic_eval_seed(3, 2) == vapo.periodic_eval_seed(3, 2)


def test_evaluate_refuses_a_bad_action_and_passes_on_what_the_policy_raises():
    env = vapo.VapoLocalEnv("local-sac", "lift", objects="marker", **MODELS)
    with pytest.raises(ValueError, match="expected 5 components"):
        env.evaluate(lambda obs: [0.0, 1.0], seed=0, episodes=1)

    class Stop(Exception):
        pass

    def raising(obs):
        raise Stop("from the policy")

    with pytest.raises(Stop, match="from the policy"):
        env.evaluate(raising, seed=0, episodes=1)
    with pytest.raises(ValueError, match="seed"):
        env.evaluate(lambda obs: [0.0] * 5, seed=None, episodes=1)
    with pytest.raises(ValueError, match="episodes"):
        env.evaluate(lambda obs: [0.0] * 5, seed=0, episodes=0)
    # The env steps on afterwards.
    env.reset(seed=1)
    env.step(np.zeros(5))
