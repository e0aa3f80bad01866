"""The dependency direction of DESIGN.md, checked on every import statement (lazy ones too).

octree <- planner <- server; client knows only proto; sim is a robot (client) with its own
ground truth, independent of the octree and planner it is meant to test; clients/* use only
genmos.client.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package dir -> import prefixes it must never use
FORBIDDEN = {
    "genmos/octree": ("grpc", "google.protobuf", "genmos.proto", "genmos.server", "genmos.client",
                      "genmos.planner", "genmos.sim", "genmos.bench"),
    "genmos/planner": ("grpc", "google.protobuf", "genmos.proto", "genmos.server", "genmos.client",
                       "genmos.sim", "genmos.bench"),
    "genmos/client": ("genmos.server", "genmos.planner", "genmos.octree", "genmos.sim", "genmos.bench",
                      "genmos.config", "scipy", "open3d", "pomdp_py", "pydantic", "cv2"),
    "genmos/sim": ("genmos.octree", "genmos.planner"),
    "clients": ("genmos.server", "genmos.planner", "genmos.octree", "genmos.sim", "genmos.bench",
                "genmos.config", "genmos.errors"),
}


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def _violations(package: str, forbidden: tuple[str, ...]) -> list[str]:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, name in _imports(path):
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    return bad


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_layer_imports(package):
    assert _violations(package, FORBIDDEN[package]) == []


def test_the_checker_sees_lazy_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "genmos" / "sim"
    pkg.mkdir(parents=True)
    (pkg / "x.py").write_text("def f():\n    from genmos.octree.belief import OctreeBelief\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert _violations("genmos/sim", FORBIDDEN["genmos/sim"]) == ["genmos/sim/x.py:2 imports genmos.octree.belief"]
