"""vapo.experiment on a local Ray instance of 2 CPUs: a tiny lift-seen experiment (one seed,
both methods, on the shipped affordance models) whose two policy runs and evaluations run as
Ray tasks, one of the runs continued from a run stopped short, writes the files that
`vapo experiment --jobs 2` writes, and the report, which adopts the tasks' outputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import REPO, run_vapo, vapo_binary

ray = pytest.importorskip("ray", reason="ray is not installed (scripts/setup installs it)")

import vapo.experiment  # noqa: E402  (after the skip: the module's tasks need ray)

SHIPPED = REPO / "assets" / "pretrained"
TINY = [
    "objects.seen=hammer_1,marker",
    "policy.steps=40",
    "policy.run.sac.learning_starts=10",
    "policy.run.sac.batch_size=16",
    "policy.run.sac.hidden_dim=64",
    "policy.run.sac.layers=2",
    "policy.run.sac.buffer_size=1000",
    "policy.run.eval_every_steps=20",
    "policy.run.checkpoint_every_steps=10",
    "policy.run.task.max_policy_steps=8",
    "evaluation.episodes_per_object=1",
    "device=cpu",
]
RUNS = ("vapo-seed0", "local-sac-seed0")


def experiment_args(out: Path) -> list[str]:
    args = ["lift-seen", "--seeds", "1", "--out", str(out)]
    args += ["--static-model", str(SHIPPED / "static_model")]
    args += ["--gripper-model", str(SHIPPED / "gripper_model")]
    for item in TINY:
        args += ["--set", item]
    return args


def test_ray_tasks_make_the_files_of_jobs_2_and_the_report_adopts_them(tmp_path, monkeypatch):
    # Ray runs its workers at a raised niceness (its worker_niceness, 15), at which the tasks
    # hardly run beside the other work of a busy machine.
    monkeypatch.setenv("RAY_worker_niceness", "0")
    binary = str(vapo_binary())
    by_ray = tmp_path / "ray"

    # A run stopped short, as a node that died mid-run leaves it: the plan's own command,
    # to fewer steps.
    planned = vapo.experiment.plan(experiment_args(by_ray), binary)
    assert sorted(Path(r["dir"]).name for r in planned["runs"]) == sorted(RUNS)
    assert [e["after"] for e in planned["evaluations"]] == [r["stage"] for r in planned["runs"]]
    short = list(planned["runs"][0]["train"])
    short[short.index("--steps") + 1] = "15"
    run_vapo(*short)

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        result = vapo.experiment.run(experiment_args(by_ray), binary, log=lambda _: None)
    finally:
        ray.shutdown()
    assert sorted(t["stage"] for t in result["tasks"]) == sorted(
        [f"lift-seen/{r}" for r in RUNS] + [f"lift-seen/eval/{r}" for r in RUNS]
    )
    summary = json.loads((by_ray / "summary.json").read_text())
    assert {s["name"]: s["last"] for s in summary["stages"]} == {
        f"lift-seen/{name}": "adopted" for r in RUNS for name in (r, f"eval/{r}")
    }
    assert (by_ray / "report.md").read_text().startswith("#")

    by_jobs = tmp_path / "jobs"
    run_vapo("experiment", *experiment_args(by_jobs), "--jobs", "2", "--json")
    for run in RUNS:
        for name in ("metrics.csv", "checkpoint.json", "evals.json"):
            made, expected = by_ray / "lift-seen" / run / name, by_jobs / "lift-seen" / run / name
            assert made.read_bytes() == expected.read_bytes(), f"{run}/{name} differs"
        made, expected = (d / "lift-seen" / "eval" / f"{run}.json" for d in (by_ray, by_jobs))
        assert made.read_bytes() == expected.read_bytes(), f"eval/{run}.json differs"
    jobs_summary = json.loads((by_jobs / "summary.json").read_text())
    assert summary["lift"] == json.loads(
        json.dumps(jobs_summary["lift"]).replace(str(by_jobs), str(by_ray))
    )

    # Up to date now: the plan hands out nothing, and a second driver only reports.
    assert vapo.experiment.plan(experiment_args(by_ray), binary) == {
        "out": str(by_ray), "runs": [], "evaluations": []
    }
