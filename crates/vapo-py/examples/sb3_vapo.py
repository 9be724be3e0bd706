"""Stable-Baselines3's SAC on VAPO's local task (``vapo/VapoLift-v0``) or local-SAC's
(``vapo/LocalSacLift-v0``), with vapo's own settings where SB3 has them, as an outside check of
vapo's learner on its real task.

    python crates/vapo-py/examples/sb3_vapo.py --env vapo/VapoLift-v0 --steps 12000 --seed 0 \\
        --out runs/sb3-vapo-s0

The features extractor is vapo's CPU encoder (conv 8x8/4 16, 4x4/2 32, 3x3/1 64, spatial
softmax, linear to 16) over the image channels, concatenated with the state. What differs from
vapo's SAC, by SB3's design: plain MLP trunks (4 x 128, not D2RL's dense connections), the
gripper as a fifth continuous component (> 0 open) instead of a two-way head, separate
encoders for actor and critic (SB3's default ``share_features_extractor=False`` for SAC), no
random shift. Kept: batch 64, buffer 1e5, Adam 3e-4, gamma 0.99, tau 0.005, 1000 random
steps, an update every second step, initial temperature 0.01, target entropy -5, the preset's
reward. Evaluates as vapo's run of the same seed does (``eval_every_steps`` 2 000, the env's
periodic evaluation: 2 episodes per seen object, on that run's scenes through
``vapo.periodic_eval_seed``), so its ``evals.csv`` pairs with a vapo run's ``evals.json``;
writes the training episodes (``episodes.csv``: env step at each end, success) and the wall
time per training step, evaluations excluded (``summary.json``).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

import vapo  # noqa: F401  (registers the envs)

PRETRAINED = Path(__file__).resolve().parents[3] / "assets" / "pretrained"


class VapoEncoder(BaseFeaturesExtractor):
    """vapo's encoder (nets.rs) over ``image`` (SB3 scales uint8 images to [0, 1]; vapo's
    x / 127.5 - 1 is the same up to an affine map the first layer absorbs), then the state."""

    def __init__(self, space: gym.spaces.Dict, latent: int = 16):
        channels, side, _ = space["image"].shape
        super().__init__(space, latent + space["state"].shape[0])
        self.convs = nn.Sequential(
            nn.Conv2d(channels, 16, 8, stride=4), nn.ReLU(),
            nn.Conv2d(16, 32, 4, stride=2), nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=1), nn.ReLU(),
        )
        with torch.no_grad():
            last = self.convs(torch.zeros(1, channels, side, side)).shape[-1]
        line = torch.linspace(-1.0, 1.0, last)
        grid = torch.stack(
            [line.view(1, last).expand(last, last).flatten(), line.view(last, 1).expand(last, last).flatten()], 1
        )
        self.register_buffer("grid", grid)
        self.fc = nn.Linear(2 * 64, latent)

    def forward(self, obs):
        maps = self.convs(obs["image"])
        attention = maps.flatten(2).softmax(-1)
        keypoints = (attention @ self.grid).flatten(1)
        return torch.cat([self.fc(keypoints), obs["state"]], 1)


class Episodes(BaseCallback):
    """Each finished training episode's end step and success, and vapo's periodic evaluation:
    at step 0 and after the first episode to end at or past each multiple of ``every`` steps,
    the deterministic policy on ``eval_env`` (a second env: SB3's own has its next episode
    running) on the scenes of vapo's evaluation ``index`` of a run seeded ``seed``."""

    def __init__(self, eval_env: gym.Env, seed: int, every: int):
        super().__init__()
        self.eval_env, self.seed, self.every = eval_env, seed, every
        self.rows: list[tuple[int, int]] = []
        self.evals: list[dict] = []
        self.eval_s = 0.0

    def evaluate(self) -> None:
        start = time.perf_counter()
        index = len(self.evals)
        report = self.eval_env.unwrapped.evaluate(
            lambda obs: self.model.predict(obs, deterministic=True)[0],
            seed=vapo.periodic_eval_seed(self.seed, index),
        )
        self.evals.append({"step": self.num_timesteps, "episodes": report["episodes"],
                           "successes": report["successes"],
                           "success_rate": report["success_rate"]})
        self.eval_s += time.perf_counter() - start

    def _on_training_start(self) -> None:
        self.evaluate()

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done:
                self.rows.append((self.num_timesteps, int(bool(info.get("is_success", False)))))
                if self.num_timesteps >= self.every * len(self.evals):
                    self.evaluate()
        return True


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="vapo/VapoLift-v0")
    parser.add_argument("--steps", type=int, default=12_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=2_000,
                        help="env steps between periodic evaluations (vapo's eval_every_steps)")
    parser.add_argument("--static-model", default=str(PRETRAINED / "static_model"))
    parser.add_argument("--gripper-model", default=str(PRETRAINED / "gripper_model"))
    parser.add_argument("--out", required=True,
                        help="a new folder: episodes.csv, evals.csv, summary.json")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=False)
    torch.set_num_threads(1)
    kwargs = {"static_model": args.static_model}
    if "Vapo" in args.env:
        kwargs["gripper_model"] = args.gripper_model
    env = gym.make(args.env, **kwargs)
    model = SAC(
        "MultiInputPolicy",
        env,
        buffer_size=100_000,
        batch_size=64,
        learning_rate=3e-4,
        gamma=0.99,
        tau=0.005,
        learning_starts=1000,
        train_freq=2,
        gradient_steps=1,
        ent_coef="auto_0.01",
        target_entropy=-5.0,
        policy_kwargs={
            "net_arch": [128, 128, 128, 128],
            "features_extractor_class": VapoEncoder,
        },
        seed=args.seed,
        device="cpu",
    )
    episodes = Episodes(gym.make(args.env, **kwargs), args.seed, args.eval_every)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=episodes)
    # SB3 stops at the budget mid-episode; vapo's run evaluates once more at its end.
    if episodes.evals[-1]["step"] < args.steps:
        episodes.evaluate()
    wall = time.perf_counter() - start - episodes.eval_s
    with (out / "episodes.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["step", "success"])
        writer.writerows(episodes.rows)
    with (out / "evals.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["step", "episodes", "successes", "success_rate"])
        writer.writeheader()
        writer.writerows(episodes.evals)
    summary = {"env": args.env, "seed": args.seed, "steps": args.steps,
               "episodes": len(episodes.rows), "train_wall_s": wall, "eval_wall_s": episodes.eval_s,
               "ms_per_step": 1000 * wall / args.steps,
               "final_success_rate": episodes.evals[-1]["success_rate"]}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
