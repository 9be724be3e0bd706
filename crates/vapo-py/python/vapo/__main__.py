"""``python -m vapo``: what the package offers, from its own docstrings: the Gymnasium env ids,
the functions and classes of ``vapo``, and the commands ``python -m vapo.NAME`` runs."""

from __future__ import annotations

import importlib
import inspect
import sys
from typing import Sequence

import gymnasium as gym

import vapo

#: The modules with a command line (``python -m vapo.NAME --help``), imported only to list them.
COMMANDS = ("bench", "experiment")


def _summary(obj: object) -> str:
    """The first paragraph of an object's docstring, on one line."""
    doc = inspect.getdoc(obj) or ""
    return doc.split("\n\n")[0].replace("\n", " ")


def overview() -> str:
    """The text ``python -m vapo`` prints: env ids, functions and classes, commands."""
    lines = [f"vapo {vapo.__version__}: {_summary(vapo)}", "", "Gymnasium envs:"]
    lines += [f"  {env_id}" for env_id in sorted(gym.registry) if env_id.startswith("vapo/")]
    lines += ["", "Functions and classes (help(vapo.NAME) for each):"]
    lines += [f"  {name}: {_summary(getattr(vapo, name))}" for name in sorted(vapo.__all__)]
    lines += ["", "Commands (python -m vapo.NAME --help):"]
    lines += [f"  {name}: {_summary(importlib.import_module(f'vapo.{name}'))}" for name in COMMANDS]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Prints :func:`overview`; ``--help`` and ``-h`` are the only arguments it takes."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args not in ([], ["--help"], ["-h"]):
        print(f"python -m vapo: unknown arguments {args}: try python -m vapo --help", file=sys.stderr)
        return 2
    print(overview())
    return 0


if __name__ == "__main__":
    sys.exit(main())
