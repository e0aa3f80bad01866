"""Mutation testing per package (``make mutants``): mutmut over genmos/octree, genmos/planner and
genmos/server/convert.py, each package with only its own fast tests.

mutmut reads its configuration from ``pyproject.toml`` in the working directory, so each package
runs in its own copy of the repository's sources and tests, ``out/mutmut/<package>/``, whose
``[tool.mutmut]`` names that package's files and tests (``PACKAGES``); mutmut then runs, for
each mutant, the tests of that selection that execute the mutated function. The copies persist:
a re-run tests only the functions changed since (mutmut's own bookkeeping). Afterwards every
package's results are summarised, and every mutant not killed is listed, in ``--report``.

    python scripts/mutants.py [octree planner convert] [--max-children N] [--report PATH]
    python scripts/mutants.py planner --sample 300   # a seeded random sample of the mutants
    python scripts/mutants.py --report-only          # summarise the runs made so far

``--sample N`` generates the mutants of the current sources first, then runs N of them drawn at random (seed
``--seed``) instead of all, for a score with a confidence interval when a full run does not fit
(mutmut's own order, fastest tests first, would bias a partial run). ``--seed`` given several times
draws one sample per seed and runs their union (so that a later run re-tests every drawn mutant its
new tests may kill). The draws are written to ``out/mutmut/<package>/sample-<seed>.txt`` (their union
to ``sample.txt``) and the report scores each draw and the union separately.
"""

from __future__ import annotations

import argparse
import collections
import filecmp
import json
import math
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WORK = REPO / "out" / "mutmut"
MUTMUT = Path(sys.executable).with_name("mutmut")

# package -> (files to mutate, tests that may kill them)
PACKAGES = {
    "octree": (["genmos/octree/*"], ["tests/octree"]),
    "planner": (["genmos/planner/*"], ["tests/planner"]),
    "convert": (["genmos/server/convert.py"],
                ["tests/server/test_server_convert_fields.py", "tests/server/test_server_errors_convert.py",
                 "tests/server/test_server_bad_inputs.py"]),
}
COPIED = ["genmos", "tests", "scenes", "pyproject.toml"]


def _sync(src: Path, dst: Path) -> None:
    """Make ``dst`` a copy of ``src`` (files rewritten only when their content differs, with a new
    modification time: mutmut regenerates the mutants of a source newer than them)."""
    if src.is_file():
        if not dst.exists() or not filecmp.cmp(src, dst, shallow=False):
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
        return
    dst.mkdir(parents=True, exist_ok=True)
    keep = set()
    for p in src.iterdir():
        if p.name in ("__pycache__", ".pytest_cache") or p.suffix == ".pyc":
            continue
        keep.add(p.name)
        _sync(p, dst / p.name)
    for p in dst.iterdir():
        if p.name not in keep and p.name != "__pycache__":
            shutil.rmtree(p) if p.is_dir() else p.unlink()


def _toml_list(items) -> str:
    return "[" + ", ".join(f'"{x}"' for x in items) + "]"


def prepare(pkg: str) -> Path:
    """``out/mutmut/<pkg>/``: the sources and tests, its pyproject limited to the package."""
    d = WORK / pkg
    for name in COPIED:
        _sync(REPO / name, d / name)
    only, tests = PACKAGES[pkg]
    text = (REPO / "pyproject.toml").read_text()
    text = re.sub(r"^only_mutate = .*$", f"only_mutate = {_toml_list(only)}", text, flags=re.MULTILINE)
    text = re.sub(r"^pytest_add_cli_args_test_selection = .*$",
                  f"pytest_add_cli_args_test_selection = {_toml_list(tests)}", text, flags=re.MULTILINE)
    # every line is mutated: a mutant on a line no test runs counts as surviving (and no coverage
    # pass of the tests is needed before each run)
    text = re.sub(r"^mutate_only_covered_lines = .*$", "mutate_only_covered_lines = false", text, flags=re.MULTILINE)
    (d / "pyproject.toml").write_text(text)
    return d


def results(pkg: str) -> dict[str, str]:
    """mutant name -> status of the package's run so far (empty if never run), read from mutmut's
    per-file ``.meta`` results (``mutmut results`` leaves out the files whose sources changed
    since their mutants were generated, though their results stand)."""
    from mutmut.stats import status_by_exit_code

    out = {}
    for meta in sorted((WORK / pkg / "mutants").rglob("*.meta")):
        for _ in range(20):  # a running mutmut may be rewriting the file
            try:
                data = json.loads(meta.read_text())
                break
            except json.JSONDecodeError:
                time.sleep(0.5)
        for name, code in data.get("exit_code_by_key", {}).items():
            out[name] = status_by_exit_code[code]
    return out


def mutant_names(pkg: str) -> list[str]:
    """Every generated mutant of the package (empty before its first run)."""
    names = []
    for meta in sorted((WORK / pkg / "mutants").rglob("*.meta")):
        names += json.loads(meta.read_text()).get("exit_code_by_key", {})
    return sorted(names)


# mutmut 3.10's own generation steps of ``mutmut run`` (before its test-tracing pass), so that a
# sample can be drawn from the mutants of the current sources without running any test.
_GENERATE = """
from os import makedirs
from mutmut.__main__ import create_mutants, store_lines_covered_by_tests
from mutmut.configuration import config, get_mutants_dir
from mutmut.mutation.trampoline import set_mutant_under_test
from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths
set_mutant_under_test("mutant_generation")
config()
makedirs(get_mutants_dir(), exist_ok=True)
copy_src_dir(); copy_also_copy_files(); setup_source_paths(); store_lines_covered_by_tests()
print(create_mutants(%d))
"""


def generate(pkg: str, max_children: int) -> None:
    """Bring the package's mutants up to date with its sources (no tests run)."""
    subprocess.run([sys.executable, "-c", _GENERATE % max_children], cwd=WORK / pkg, check=True)


def draw_sample(pkg: str, n: int, seeds: list[int]) -> list[str]:
    names = mutant_names(pkg)
    if not names:
        raise SystemExit(f"{pkg}: no mutants generated")
    for old in (WORK / pkg).glob("sample-*.txt"):
        old.unlink()
    union: set[str] = set()
    for seed in seeds:
        pick = sorted(random.Random(seed).sample(names, min(n, len(names))))
        (WORK / pkg / f"sample-{seed}.txt").write_text("\n".join(pick) + "\n")
        union |= set(pick)
    (WORK / pkg / "sample.txt").write_text("\n".join(sorted(union)) + "\n")
    return sorted(union)


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


def _score(statuses) -> tuple[str, int, int]:
    """(detail, killed, checked): a time-out counts as killed; a mutant no test runs ("no tests") is
    checked and not killed (a survivor); only "not checked" (not run yet) is left out."""
    count = collections.Counter(statuses)
    killed = count["killed"] + count["timeout"]
    checked = sum(v for k, v in count.items() if k != "not checked")
    detail = ", ".join(f"{k} {v}" for k, v in sorted(count.items()))
    return detail, killed, checked


def report(path: Path) -> str:
    """Write the per-package summary and every non-killed mutant to ``path``; return the summary."""
    lines, summary = [], []
    for pkg in PACKAGES:
        res = results(pkg)
        if not res:
            summary.append(f"{pkg}: not run")
            continue
        detail, killed, checked = _score(res.values())
        score = 100.0 * killed / checked if checked else 0.0
        summary.append(f"{pkg}: {score:.1f}% killed of {checked} checked ({len(res)} mutants: {detail})")
        draws = sorted((WORK / pkg).glob("sample-*.txt"), key=lambda f: int(f.stem.split("-", 1)[1]))
        if len(draws) > 1:
            draws.append(WORK / pkg / "sample.txt")
        elif not draws and (WORK / pkg / "sample.txt").exists():
            draws = [WORK / pkg / "sample.txt"]
        for sample_file in draws:
            sample = sample_file.read_text().split()
            what = "the union of the draws" if sample_file.stem == "sample" and len(draws) > 1 else (
                f"seed {sample_file.stem.split('-', 1)[1]}" if "-" in sample_file.stem else "sample")
            detail, killed, checked = _score(res.get(m, "not checked") for m in sample)
            lo, hi = _wilson(killed, checked)
            summary.append(f"  random sample of {len(sample)} ({what}): {100.0 * killed / max(checked, 1):.1f}% "
                           f"killed of {checked} checked (95% interval {100 * lo:.1f}-{100 * hi:.1f}%; {detail})")
        lines += [f"{name}: {status}" for name, status in sorted(res.items()) if status not in ("killed", "timeout")]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(summary + [""] + lines) + "\n")
    return "\n".join(summary)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("packages", nargs="*", help=f"some of {', '.join(PACKAGES)} (default: all)")
    ap.add_argument("--max-children", type=int, default=2)
    ap.add_argument("--report", type=Path, default=REPO / "out" / "mutants.txt")
    ap.add_argument("--report-only", action="store_true", help="only summarise the runs made so far")
    ap.add_argument("--sample", type=int, default=None, help="run this many randomly drawn mutants per package")
    ap.add_argument("--seed", type=int, action="append", default=None,
                    help="seed of --sample (default 0); give it several times for one draw per seed")
    ap.add_argument("--keep-copy", action="store_true",
                    help="run on the package's copy as it is (do not bring in the current sources and tests)")
    args = ap.parse_args(argv)
    unknown = [p for p in args.packages if p not in PACKAGES]
    if unknown:
        ap.error(f"unknown package(s) {', '.join(unknown)}: choose from {', '.join(PACKAGES)}")
    if not args.report_only:
        for pkg in args.packages or list(PACKAGES):
            d = WORK / pkg if args.keep_copy else prepare(pkg)
            print(f"== mutmut on {pkg} in {d}", flush=True)
            if args.sample:
                generate(pkg, args.max_children)
            names = draw_sample(pkg, args.sample, args.seed or [0]) if args.sample else []
            subprocess.run([str(MUTMUT), "run", "--max-children", str(args.max_children), *names], cwd=d,
                           check=False)
    print(report(args.report))
    print(f"report: {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
