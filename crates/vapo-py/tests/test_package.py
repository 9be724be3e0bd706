"""The package describes itself: every public function, class and method has a docstring and
type hints, and `python -m vapo --help` lists the env ids, the public names and the commands."""

from __future__ import annotations

import inspect
import subprocess
import sys

import gymnasium as gym

import vapo
import vapo.bench
import vapo.experiment

MODULES = (vapo, vapo.bench, vapo.experiment)


def public_callables():
    """(qualified name, object) of every public function, class and method of the modules."""
    for module in MODULES:
        for name in getattr(module, "__all__", [n for n in vars(module) if not n.startswith("_")]):
            obj = getattr(module, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if obj.__module__.split(".")[0] != "vapo":
                continue
            yield f"{module.__name__}.{name}", obj
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if inspect.isfunction(member) and (attr == "__init__" or not attr.startswith("_")):
                        yield f"{module.__name__}.{name}.{attr}", member
                    elif isinstance(member, property):
                        yield f"{module.__name__}.{name}.{attr}", member.fget


def test_every_public_callable_has_a_docstring_and_type_hints():
    undocumented, unhinted = [], []
    for name, obj in public_callables():
        if not name.endswith(".__init__") and not inspect.getdoc(obj):
            undocumented.append(name)
        if inspect.isfunction(obj):
            signature = inspect.signature(obj)
            plain = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
            missing = [
                p.name for p in signature.parameters.values()
                if p.name != "self" and p.kind not in plain and p.annotation is inspect.Parameter.empty
            ]
            if missing or signature.return_annotation is inspect.Signature.empty:
                unhinted.append(f"{name}({', '.join(missing)})")
    assert not undocumented, f"no docstring: {undocumented}"
    assert not unhinted, f"parameters or return without a type hint: {unhinted}"


def test_python_m_vapo_help_lists_the_envs_the_names_and_the_commands():
    out = subprocess.run([sys.executable, "-m", "vapo", "--help"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    ids = [env_id for env_id in gym.registry if env_id.startswith("vapo/")]
    assert "vapo/VapoLift-v0" in ids
    for needle in [*ids, *vapo.__all__, "bench:", "experiment:"]:
        assert needle in out.stdout, f"{needle} not listed:\n{out.stdout}"
    wrong = subprocess.run([sys.executable, "-m", "vapo", "--nope"], capture_output=True, text=True)
    assert wrong.returncode == 2 and "--nope" in wrong.stderr
