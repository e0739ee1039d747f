"""Benchmarks only: run a measurement against an earlier revision of the library, in the same run.

A speed-up is measured against the implementation it replaces on the same machine at the same
time. `legacy_package(rev)` unpacks the library of git revision `rev` (`git archive`) into a temp
folder laid out as the installed package `opgrasp`; `run_worker(script, args, package)` runs a
benchmark script's `--worker` mode in a fresh interpreter whose `import opgrasp` finds that
package first (PYTHONPATH comes before the editable install's finder). The current side is the
committed HEAD, unpacked the same way, so both sides pay the same process start and import costs.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import tempfile
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# The last commit before issue 12's planner and input work (the branch point of `speed`).
BASELINE = "2c5a759"
# main before issue 12's second round (the branch point of `speed2`): the previous implementation.
PREVIOUS = "558dbde"
_LAYOUT = {"opgrasp": "opgrasp", "planner": "opgrasp/planner", "sim": "opgrasp/sim",
           "experiments": "opgrasp/experiments", "assets": "opgrasp/assets"}


@lru_cache(maxsize=None)
def legacy_package(rev: str = BASELINE) -> Path:
    """A folder holding revision `rev`'s package `opgrasp` (for PYTHONPATH)."""
    out = Path(tempfile.mkdtemp(prefix=f"opgrasp-{rev}-"))
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev, *_LAYOUT],
                             check=True, capture_output=True).stdout
    src = out / "src"
    with tarfile.open(fileobj=__import__("io").BytesIO(archive)) as tar:
        tar.extractall(src, filter="data")
    pkg = out / "pkg"
    (pkg / "opgrasp").parent.mkdir(parents=True, exist_ok=True)
    (src / "opgrasp").rename(pkg / "opgrasp")
    for folder, target in _LAYOUT.items():
        if folder != "opgrasp":
            (src / folder).rename(pkg / target)
    return pkg


def current_package() -> Path:
    """The committed HEAD, unpacked the same way: both sides import alike, and edits made while a
    benchmark runs do not leak into it (commit before benchmarking)."""
    return legacy_package(git_revision("HEAD"))


def git_revision(rev: str = "HEAD") -> str:
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True,
                          capture_output=True, text=True).stdout.strip()


def run_worker(script: Path, args: dict, package: Path, env: dict | None = None, timeout: float = 3600,
               python: str | None = None) -> dict:
    """Run `python script --worker JSON` with `package` first on the path; its last stdout line is JSON.
    `python`: another interpreter (e.g. a venv with another MuJoCo); None: this one."""
    environment = {**os.environ, "PYTHONPATH": str(package), **(env or {})}
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        environment.setdefault(var, "1")
    done = subprocess.run([python or sys.executable, str(script), "--worker", json.dumps(args)], env=environment,
                          capture_output=True, text=True, timeout=timeout, cwd=str(ROOT))
    if done.returncode != 0:
        raise RuntimeError(f"{script.name} worker failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def summary(times) -> dict:
    """min, median and all of a list of seconds."""
    import numpy as np
    t = np.asarray(times, dtype=float)
    return {"min_s": float(t.min()), "median_s": float(np.median(t)), "runs": len(t), "all_s": [round(float(x), 6) for x in t]}
