"""Shared fixtures: the `vapo` binary (built by `cargo test --release --workspace` or
`cargo build --release`) and a small collected, labelled and trained dataset."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import torch

# One thread: reproducible torch arithmetic, and no oversubscription beside the env threads.
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[3]


def vapo_binary() -> Path:
    binary = REPO / "target" / "release" / "vapo"
    assert binary.exists(), f"{binary} not found: run cargo build --release first"
    return binary


def run_vapo(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run([str(vapo_binary()), *args], capture_output=True, text=True)
    if check:
        assert out.returncode == 0, f"vapo {' '.join(args)}: {out.stderr}"
    return out


def last_json(out: subprocess.CompletedProcess) -> dict:
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory) -> dict[str, Path]:
    """Two tabletop play episodes of 160 frames (seed 5), their labels, and a gripper model
    trained for one epoch on them."""
    root = tmp_path_factory.mktemp("data")
    play, labels, run = root / "play", root / "labels", root / "run"
    run_vapo("collect", "--scene", "tabletop", "--objects", "seen", "--episodes", "2",
             "--frames", "160", "--seed", "5", "--out", str(play))
    run_vapo("label", "--play", str(play), "--out", str(labels))
    run_vapo("train-affordance", "--data", str(labels), "--camera", "gripper", "--device",
             "cpu", "--epochs", "1", "--out", str(run))
    return {"play": play, "labels": labels, "run": run}
