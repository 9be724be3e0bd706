"""``vapo experiment`` with its policy runs and final evaluations as Ray tasks, on the nodes of a
Ray cluster that share the experiment's folder.

    python -m vapo.experiment lift-seen --out /shared/exp --seeds 3 --ray auto
    python -m vapo.experiment lift-seen --out /tmp/exp --seeds 1 --ray local --cpus 2

Every argument but the driver's own (``--ray``, ``--vapo``, ``--cpus``, ``--cpus-per-task``,
``--retries``, ``--json``) goes to ``vapo experiment`` unchanged. The driver runs
``vapo experiment ARGS --plan --json``, which makes the stages before the policy runs (play,
labels, affordance models) on the driver's node and prints the runs and evaluations that are
not up to date, each as the ``vapo train-policy`` or ``vapo eval`` command that makes it. Each
becomes a Ray task running that command (an evaluation after its run); then
``vapo experiment ARGS`` adopts what the tasks made, whose records match, and writes the
report. The stage records (``DIR/stages.json``) stay with the driver; a task writes only its
run's folder or its evaluation's file.

A task whose node dies is retried on another node (``retries``), where the run continues from
its last checkpoint (``vapo train-policy --resume``); a stopped driver, run again, continues
what it left.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = ["plan", "run", "main"]


def _vapo(vapo: str, args: Sequence[str]) -> dict[str, Any]:
    """Runs ``vapo ARGS`` (its stderr, the stage lines, passes through) and returns the JSON
    object of its last output line."""
    out = subprocess.run([vapo, *args], stdout=subprocess.PIPE, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"vapo {shlex.join(args)} failed (exit status {out.returncode})")
    lines = out.stdout.strip().splitlines()
    if not lines:
        raise RuntimeError(f"vapo {shlex.join(args)} printed nothing")
    return json.loads(lines[-1])


def plan(experiment_args: Sequence[str], vapo: str = "vapo") -> dict[str, Any]:
    """``vapo experiment ARGS --plan --json``: makes the stages before the policy runs and
    returns the runs (``stage``, ``dir``, ``train`` and ``resume`` argument lists) and the
    evaluations (``stage``, ``file``, ``after``: the run stage it waits for or None, and
    ``command``) that are not up to date."""
    return _vapo(vapo, [*_experiment(experiment_args), "--plan"])


def _experiment(experiment_args: Sequence[str]) -> list[str]:
    """``experiment ARGS --json``, refusing the flags the driver sets itself."""
    for flag in ("--plan", "--json"):
        if flag in experiment_args:
            raise ValueError(f"{flag} is the driver's to give: leave it out of the experiment's arguments")
    return ["experiment", *experiment_args, "--json"]


def _command(vapo: str, stage: str, args: Sequence[str]) -> dict[str, Any]:
    """One ``vapo`` command of a stage, on the node the task landed on."""
    started = time.perf_counter()
    out = subprocess.run([vapo, *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(
            f"{stage}: vapo {shlex.join(args)} failed on {socket.gethostname()} "
            f"(exit status {out.returncode}):\n{out.stderr[-4000:]}"
        )
    return {"stage": stage, "host": socket.gethostname(), "wall_s": time.perf_counter() - started}


def _train(vapo: str, run: dict[str, Any]) -> dict[str, Any]:
    """A policy run: started, or continued from its last checkpoint where its folder holds a
    run (a task retried after its node died, or a run an earlier invocation stopped short)."""
    resume = (Path(run["dir"]) / "run.json").exists()
    return _command(vapo, run["stage"], run["resume"] if resume else run["train"])


def _evaluate(vapo: str, evaluation: dict[str, Any], *trained: dict[str, Any]) -> dict[str, Any]:
    """A final evaluation; Ray starts it once the tasks of ``trained`` (its run's) finished."""
    return _command(vapo, evaluation["stage"], evaluation["command"])


def run(
    experiment_args: Sequence[str],
    vapo: str = "vapo",
    cpus_per_task: float = 1,
    retries: int = 3,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Runs ``vapo experiment ARGS`` with its policy runs and final evaluations as Ray tasks on
    the Ray instance this process is connected to (``ray.init`` first), each task asking for
    ``cpus_per_task`` CPUs and retried ``retries`` times when its worker or node dies.

    Returns ``summary`` (the experiment's ``--json`` line: ``report``, ``summary``, ``stages``),
    ``tasks`` (each task's ``stage``, ``host`` and ``wall_s``) and ``wall_s``. A failed task
    stops the driver with the failures named after the other tasks finished; the report is
    then not written, and running the driver again continues.
    """
    import ray

    if not ray.is_initialized():
        raise RuntimeError("connect to Ray first: ray.init(address=...) or ray.init(num_cpus=N)")
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    started = time.perf_counter()
    work = plan(experiment_args, vapo)
    options = {"num_cpus": cpus_per_task, "max_retries": retries}
    train = ray.remote(**options)(_train)
    evaluate = ray.remote(**options)(_evaluate)
    trained = {r["stage"]: train.remote(vapo, r) for r in work["runs"]}
    evaluated = [
        evaluate.remote(vapo, e, *([trained[e["after"]]] if e["after"] else []))
        for e in work["evaluations"]
    ]
    say(f"vapo.experiment: {len(trained)} policy runs and {len(evaluated)} evaluations as Ray tasks")
    pending = [*trained.values(), *evaluated]
    tasks, failures = [], []
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        try:
            task = ray.get(done[0])
        except ray.exceptions.RayError as error:
            failures.append(str(error))
            continue
        tasks.append(task)
        say(f"{task['stage']}: made on {task['host']} in {task['wall_s']:.1f} s")
    if failures:
        raise RuntimeError(
            f"{len(failures)} of {len(trained) + len(evaluated)} tasks failed; running the "
            "driver again continues:\n" + "\n".join(failures)
        )
    summary = _vapo(vapo, _experiment(experiment_args))
    return {"summary": summary, "tasks": tasks, "wall_s": time.perf_counter() - started}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m vapo.experiment``: parses the driver's options, connects to Ray and calls
    :func:`run` with every other argument."""
    parser = argparse.ArgumentParser(
        prog="python -m vapo.experiment",
        description="vapo experiment with its policy runs and evaluations as Ray tasks; every "
        "argument not listed here goes to `vapo experiment` (see `vapo experiment --help`).",
    )
    parser.add_argument(
        "--ray",
        required=True,
        metavar="ADDRESS",
        help="the Ray cluster: auto (a cluster this node belongs to), HOST:PORT, "
        "ray://HOST:10001, or local (a Ray instance of this process)",
    )
    parser.add_argument(
        "--vapo",
        default=os.environ.get("VAPO_BINARY", "vapo"),
        help="the vapo binary, the same path on every node (default: $VAPO_BINARY, else vapo on PATH)",
    )
    parser.add_argument("--cpus", type=int, help="with --ray local: the CPUs Ray may use")
    parser.add_argument(
        "--cpus-per-task", type=float, default=1, help="CPUs each task asks for (the --threads given)"
    )
    parser.add_argument("--retries", type=int, default=3, help="retries of a task whose node dies")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    args, experiment_args = parser.parse_known_args(argv)
    try:
        import ray
    except ImportError:
        parser.error("ray is not installed: pip install ray (scripts/setup installs it)")
    if args.ray == "local":
        ray.init(address="local", num_cpus=args.cpus)
    else:
        ray.init(address=args.ray)
    try:
        result = run(experiment_args, args.vapo, args.cpus_per_task, args.retries)
    except (RuntimeError, ValueError) as error:
        print(f"python -m vapo.experiment: error: {error}", file=sys.stderr)
        return 1
    finally:
        ray.shutdown()
    if args.json:
        print(json.dumps(result))
    else:
        summary = result["summary"]
        print(f"report: {summary['report']}")
        print(f"summary: {summary['summary']}")
        print(f"tasks: {len(result['tasks'])}, wall time {result['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
