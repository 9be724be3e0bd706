"""Stable-Baselines3's SAC with MultiInputPolicy on the lift env (gripper camera)."""

import numpy as np
import torch
from stable_baselines3 import SAC

import vapo


def sac(seed, learning_starts, train_freq):
    """Small and sparse in updates: each gradient step runs the image encoders on a batch,
    which dominates the test's time on a CPU."""
    env = vapo.make("lift", cameras=("gripper",), **{"scene.n_objects": 3})
    return SAC(
        "MultiInputPolicy",
        env,
        buffer_size=2500,
        batch_size=16,
        learning_starts=learning_starts,
        train_freq=train_freq,
        policy_kwargs={"net_arch": [32, 32], "features_extractor_kwargs": {"cnn_output_dim": 32}},
        seed=seed,
        device="cpu",
    )


def test_sac_trains_on_the_lift_env_for_a_few_thousand_steps():
    model = sac(seed=0, learning_starts=1600, train_freq=10)
    before = [p.detach().clone() for p in model.policy.actor.parameters()]
    model.learn(total_timesteps=2000)
    assert model.num_timesteps == 2000
    # gradient steps ran and moved the actor
    assert model._n_updates == (2000 - 1600) // 10
    after = list(model.policy.actor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after))
    assert all(torch.isfinite(p).all() for p in after)
    stored = model.replay_buffer.observations
    assert stored["rgb_gripper"].shape[-3:] == (3, 64, 64)  # SB3 stores images channel first
    assert model.replay_buffer.size() == 2000


def rollout(model, steps=30):
    env = vapo.make("lift", cameras=("gripper",), **{"scene.n_objects": 3})
    obs, _ = env.reset(seed=5)
    trace = []
    for _ in range(steps):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        trace.append((action.copy(), obs["robot_state"].copy(), reward))
        if terminated or truncated:
            obs, _ = env.reset()
    return trace


def test_a_seeded_sac_run_gives_the_same_rollout_twice():
    traces = []
    for _ in range(2):
        model = sac(seed=3, learning_starts=200, train_freq=10)
        model.learn(total_timesteps=300)
        traces.append(rollout(model))
    for (a1, s1, r1), (a2, s2, r2) in zip(*traces):
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_array_equal(s1, s2)
        assert r1 == r2
