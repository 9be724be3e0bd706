"""``python -m vapo.bench``: env steps per second through Python, beside the same loop in Rust.

The policy is the one ``vapo bench sim`` times: uniform random actions of the env's mode with
the gripper kept open, resetting when an episode ends (``max_steps``). Figures: ``rust`` (the
Rust loop, ``vapo_sim::bench::env_steps_per_s``, in this process), ``python_env`` (one
``vapo.make`` env stepped from Python), and ``vector_N`` (``vapo.make_vec(N)``, env steps per
second summed over its N envs, with its thread count). Prints a table, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from . import _core
from .env import make
from .vector import make_vec


def random_actions(space: gym.spaces.Box, count: int, seed: int) -> np.ndarray:
    """(count, *space.shape) uniform actions with the gripper (last component) open."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, size=(count, *space.shape))
    actions[..., -1] = space.high[..., -1]
    return actions.astype(np.float64)


def python_env_rate(steps: int, kwargs: dict[str, Any]) -> float:
    """Env steps per second of one ``vapo.make(**kwargs)`` env stepped from Python."""
    env = make(**kwargs)
    actions = random_actions(env.action_space, steps, 0)
    start = time.perf_counter()
    env.reset(seed=0)
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def vector_rate(
    n: int, steps: int, kwargs: dict[str, Any], threads: int | None
) -> tuple[float, int]:
    """Env steps per second summed over ``vapo.make_vec(n, **kwargs)``'s envs, and its
    thread count."""
    envs = make_vec(n, threads=threads, **kwargs)
    calls = max(1, steps // n)
    actions = random_actions(envs.action_space, calls, 0)
    start = time.perf_counter()
    envs.reset(seed=0)
    for batch in actions:
        envs.step(batch)
    return calls * n / (time.perf_counter() - start), envs.threads


def main(argv: Sequence[str] | None = None) -> dict:
    """``python -m vapo.bench``: measures the figures, prints the table and the JSON line, and
    returns the figures."""
    parser = argparse.ArgumentParser(prog="python -m vapo.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="lift")
    parser.add_argument("--cameras", default="gripper", help="comma-separated: gripper,static")
    parser.add_argument("--steps", type=int, default=2000, help="env steps per figure")
    parser.add_argument("--envs", default="1,8", help="vector env sizes, comma-separated")
    parser.add_argument("--threads", type=int, default=None, help="threads of the vector envs")
    parser.add_argument("--json", action="store_true", help="only the JSON line")
    args = parser.parse_args(argv)
    cameras = tuple(c for c in args.cameras.split(",") if c)
    kwargs = {"task": args.task, "cameras": cameras}
    result = {
        "task": args.task,
        "cameras": list(cameras),
        "cpus": os.cpu_count(),
        "rust_steps_per_s": _core.bench_rust(args.task, "seen", list(cameras), args.steps, 0),
        "python_env_steps_per_s": python_env_rate(args.steps, kwargs),
    }
    result["python_over_rust"] = result["rust_steps_per_s"] / result["python_env_steps_per_s"]
    for n in (int(v) for v in args.envs.split(",") if v):
        rate, threads = vector_rate(n, args.steps, kwargs, args.threads)
        result[f"vector_{n}_steps_per_s"] = rate
        result[f"vector_{n}_threads"] = threads
    if not args.json:
        for key, value in result.items():
            print(f"{key:>26}: {value:.1f}" if isinstance(value, float) else f"{key:>26}: {value}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
