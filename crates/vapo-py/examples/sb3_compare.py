"""Stable-Baselines3's SAC (``sb3_vapo.py`` runs) beside vapo's own SAC on the same local
tasks: one plot of the periodic evaluation success curves, and a table of the points.

    python crates/vapo-py/examples/sb3_compare.py \\
        --sb3 runs/sb3/VapoLift-s10 runs/sb3/VapoLift-s11 \\
        --sb3 runs/sb3/LocalSacLift-s10 runs/sb3/LocalSacLift-s11 \\
        --vapo docs/results/confirm-lift-seen/vapo-seed1? \\
        --vapo docs/results/confirm-lift-seen/local-sac-seed1? \\
        --steps 12000 --out docs/results/sb3-vs-vapo.png

Each ``--sb3`` or ``--vapo`` is one group (its runs' seeds differ, nothing else): SB3 runs are
``sb3_vapo.py`` folders (``evals.csv``, ``summary.json``), vapo runs ``vapo train-policy``
folders (``evals.json``, ``run.json``), read to their first evaluation at or past
``--steps``. The plot needs matplotlib
(``pip install matplotlib``); the table is printed as Markdown.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path


def sb3_curve(run: Path) -> tuple[str, int, list[tuple[int, float]]]:
    """An SB3 run's label, seed and (step, success rate) points."""
    summary = json.loads((run / "summary.json").read_text())
    with (run / "evals.csv").open() as f:
        points = [(int(r["step"]), float(r["success_rate"])) for r in csv.DictReader(f)]
    task = summary["env"].removeprefix("vapo/").removesuffix("-v0")
    return f"SB3 SAC, {task}", summary["seed"], points


def vapo_curve(run: Path) -> tuple[str, int, list[tuple[int, float]]]:
    """A vapo run's label, seed and (step, success rate) points."""
    config = json.loads((run / "run.json").read_text())["config"]
    points = [(e["step"], e["success_rate"]) for e in json.loads((run / "evals.json").read_text())]
    task = {"vapo": "VapoLift", "local-sac": "LocalSacLift"}[config["method"]]
    return f"vapo's SAC, {task}", config["seed"], points


def group(runs: list[Path], read, steps: int) -> dict:
    curves = [read(run) for run in runs]
    labels = {label for label, _, _ in curves}
    if len(labels) != 1:
        raise SystemExit(f"a group holds runs of one learner and task, got {sorted(labels)}")
    # Up to the first evaluation at or past the budget (vapo evaluates after the first
    # episode to end past each multiple of its interval).
    points = [c[: next((i + 1 for i, (s, _) in enumerate(c) if s >= steps), len(c))]
              for _, _, c in curves]
    n = min(len(p) for p in points)
    mean = [
        (sum(p[i][0] for p in points) / len(points), sum(p[i][1] for p in points) / len(points))
        for i in range(n)
    ]
    low = [min(p[i][1] for p in points) for i in range(n)]
    high = [max(p[i][1] for p in points) for i in range(n)]
    return {"label": labels.pop(), "seeds": [s for _, s, _ in curves], "mean": mean,
            "low": low, "high": high}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sb3", nargs="+", action="append", type=Path, default=[])
    parser.add_argument("--vapo", nargs="+", action="append", type=Path, default=[])
    parser.add_argument("--steps", type=int, default=12_000)
    parser.add_argument("--out", type=Path, help="the plot (PNG)")
    args = parser.parse_args()
    groups = [group(runs, sb3_curve, args.steps) for runs in args.sb3]
    groups += [group(runs, vapo_curve, args.steps) for runs in args.vapo]
    print("| learner, task | seeds | " + " | ".join(
        f"~{round(step, -3):.0f}" for step, _ in groups[0]["mean"]) + " |")
    print("|---|---|" + "---|" * len(groups[0]["mean"]))
    for g in groups:
        cells = " | ".join(f"{rate:.2f}" for _, rate in g["mean"])
        print(f"| {g['label']} | {', '.join(map(str, g['seeds']))} | {cells} |")
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4.5))
        for g in groups:
            x = [s for s, _ in g["mean"]]
            (line,) = ax.plot(x, [r for _, r in g["mean"]], marker="o", ms=3,
                              label=f"{g['label']} ({len(g['seeds'])} seeds)")
            ax.fill_between(x, g["low"], g["high"], color=line.get_color(), alpha=0.15)
        ax.set_xlabel("env steps")
        ax.set_ylabel("evaluation success (30 episodes, seen objects)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("mean over seeds; band: lowest to highest seed")
        fig.tight_layout()
        fig.savefig(args.out, dpi=120)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
