"""RLlib PPO on vapo's lift env, sampled by several env runners (Ray actors).

Locally (Ray starts in this process, one runner per core is sensible):

    python crates/vapo-py/examples/rllib_lift.py --runners 2 --steps 4000

On a Ray cluster whose nodes each have the same clone set up (bash scripts/setup && cargo build
--release), from the head node or through Ray Client:

    python crates/vapo-py/examples/rllib_lift.py --address auto --runners 32 --steps 1000000

Each runner builds its own ``vapo.make`` env in its own process; only observations, actions
and weights travel between nodes. Prints one line per training iteration and, last, one JSON
line with the throughput.
"""

from __future__ import annotations

import argparse
import json
import time

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.connectors.env_to_module import FlattenObservations
from ray.tune.registry import register_env


def make_lift(env_config: dict):
    import vapo  # imported in each env-runner process

    return vapo.make(
        "lift",
        cameras=tuple(env_config.get("cameras", ("gripper",))),
        **env_config.get("config", {}),
    )


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--address", default=None, help="Ray cluster address ('auto' on a node)")
    parser.add_argument("--runners", type=int, default=2, help="env runners (Ray actors)")
    parser.add_argument("--envs-per-runner", type=int, default=1)
    parser.add_argument("--steps", type=int, default=4000, help="env steps to sample in all")
    parser.add_argument("--batch", type=int, default=1000, help="env steps per training iteration")
    parser.add_argument("--cameras", default="gripper", help="comma-separated: gripper,static")
    args = parser.parse_args()

    ray.init(address=args.address)
    register_env("vapo-lift", make_lift)
    config = (
        PPOConfig()
        .environment(
            "vapo-lift",
            env_config={"cameras": [c for c in args.cameras.split(",") if c]},
        )
        .env_runners(
            num_env_runners=args.runners,
            num_envs_per_env_runner=args.envs_per_runner,
            num_cpus_per_env_runner=1,
            # The Dict observation (images and robot state) as one vector for the default MLP.
            env_to_module_connector=lambda env, spaces=None, device=None: FlattenObservations(),
        )
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=min(250, args.batch),
            num_epochs=1,
        )
    )
    algo = config.build_algo()
    start = time.perf_counter()
    sampled, iterations, sample_time = 0, 0, 0.0
    while sampled < args.steps:
        result = algo.train()
        iterations += 1
        runners = result["env_runners"]
        sampled = runners["num_env_steps_sampled_lifetime"]
        sample_time += result.get("timers", {}).get("env_runner_sampling_timer", 0.0)
        print(
            f"iteration {iterations}: {sampled} env steps, "
            f"return {runners.get('episode_return_mean', float('nan')):.3f}, "
            f"{sampled / (time.perf_counter() - start):.0f} steps/s"
        )
    elapsed = time.perf_counter() - start
    summary = {
        "runners": args.runners,
        "envs_per_runner": args.envs_per_runner,
        "env_steps": sampled,
        "iterations": iterations,
        "seconds": elapsed,
        "env_steps_per_s": sampled / elapsed,
        "sampling_seconds": sample_time,
    }
    algo.stop()
    ray.shutdown()
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
