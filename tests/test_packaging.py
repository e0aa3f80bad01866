"""The explicit package list in pyproject.toml names every package directory."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _package_dirs() -> set[str]:
    found = set()
    for init in ROOT.joinpath("genmos").rglob("__init__.py"):
        found.add(".".join(init.parent.relative_to(ROOT).parts))
    for init in ROOT.joinpath("clients").rglob("__init__.py"):
        rel = init.parent.relative_to(ROOT / "clients").parts
        found.add(".".join(("genmos_clients", *rel)))
    return found


def test_every_package_directory_is_listed():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    dirs = _package_dirs()
    assert dirs - listed == set(), f"add these packages to pyproject.toml: {sorted(dirs - listed)}"
    assert listed - dirs == set(), f"listed packages without a directory: {sorted(listed - dirs)}"
