"""Mutation check of the CI regression: each change that really makes grasps worse is applied to a
copy of the tree, and tests/test_regression.py runs on that copy. The clean copy must pass; each
mutation must fail at least one check. Writes experiments/results/study/mutations.{json,md}.

    python -m opgrasp.experiments.mutations [-o DIR]

The copy is imported instead of the installed package: its `opgrasp/` folder gets links to its
own `planner/`, `sim/`, `experiments/` and `assets/` (the installed layout), and goes first on
PYTHONPATH.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutation:
    name: str
    what: str
    path: str            # file in the tree
    old: str             # text replaced (every occurrence; must occur)
    new: str
    requires: str = ""   # a file that must exist for the mutation to apply (else: pending)
    more: tuple = ()     # further (path, old, new) edits of the same mutation
    required: bool = True  # one of issue 10's four; False: shown for information


MUTATIONS = (
    Mutation("grip_force_halved", "the gripper asset's 20 N per pad becomes 10 N (the simulator's grip)",
             "assets/grippers/plate.json", '"max_grip_force": 20.0', '"max_grip_force": 10.0'),
    Mutation("area_threshold_ignored", "every contact area passes the area test (search, back-off, offered-area test)",
             "planner/search.py", "threshold = config.min_contact_area_frac * gripper.pad_area", "threshold = 0.0",
             more=(("planner/offer.py", "    ok = touched >= config.min_contact_area_frac * gripper.pad_area\n"
                    "    if not config.offer_criterion:\n",
                    "    ok = np.ones(len(touched), bool)  # mutation: area ignored\n    if True:\n"),)),
    Mutation("palm_check_off", "the palm and plate clearance check is skipped (code, whatever the config says)",
             "planner/search.py", "    if config.check_palm:\n", "    if False:  # mutation: palm check off\n"),
    Mutation("friction_halved", "the simulator's sliding friction 1.0 becomes 0.5",
             "sim/config.py", "friction: tuple = (1.0, 0.002, 1e-4)", "friction: tuple = (0.5, 0.002, 1e-4)",
             required=False),
    Mutation("validation_off", "simulation-validated ranking is bypassed (the planner's order is used)",
             "experiments/regression.py", "VALIDATE = True", "VALIDATE = False", requires="sim/validate.py"),
)


def copy_tree(dest: Path) -> None:
    """The working tree's tracked and untracked-but-not-ignored files, and the package links."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=ROOT,
                           check=True, capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    for sub, target in (("planner", "planner"), ("sim", "sim"), ("experiments", "experiments"), ("assets", "assets")):
        link = dest / "opgrasp" / sub
        if not link.exists():
            link.symlink_to(Path("..") / target)


def apply(dest: Path, m: Mutation) -> None:
    for rel, old, new in ((m.path, m.old, m.new), *m.more):
        path = dest / rel
        text = path.read_text()
        if old not in text:
            raise RuntimeError(f"mutation {m.name}: '{old.strip()}' not found in {rel}; update experiments/mutations.py")
        path.write_text(text.replace(old, new))


def run_regression(dest: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(dest), "MPLBACKEND": "Agg",
           "OPGRASP_REGRESSION_DUMP": str(dest / "rates.json")}
    where = subprocess.run([sys.executable, "-c", "import opgrasp.planner.search as s; print(s.__file__)"], cwd=dest,
                           env=env, capture_output=True, text=True, check=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(dest.resolve()):
        raise RuntimeError(f"the copy is not the package imported ({where}); check the links")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_regression.py",
                           f"--junitxml={dest / 'junit.xml'}"], cwd=dest, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    failed, passed = [], []
    if (dest / "junit.xml").is_file():
        for case in ET.parse(dest / "junit.xml").getroot().iter("testcase"):
            (failed if case.find("failure") is not None or case.find("error") is not None else passed).append(case.get("name"))
    rates = json.loads((dest / "rates.json").read_text()) if (dest / "rates.json").is_file() else {}
    return {"returncode": proc.returncode, "failed": failed, "passed": passed, "seconds": round(seconds, 1),
            "rates": rates, "tail_of_output": proc.stdout[-1500:]}


def main(out_dir: Path) -> dict:
    from opgrasp.experiments.regression import pooled
    from opgrasp.machine import machine_info
    results = {}
    for m in (None, *MUTATIONS):
        name = "clean" if m is None else m.name
        with tempfile.TemporaryDirectory(prefix=f"opgrasp-mut-{name}-") as tmp:
            dest = Path(tmp)
            copy_tree(dest)
            if m is not None and m.requires and not (dest / m.requires).exists():
                results[name] = {"what": m.what, "required": m.required, "pending": f"{m.requires} is not in this tree"}
                print(f"{name}: pending ({m.requires} missing)", flush=True)
                continue
            if m is not None:
                apply(dest, m)
            res = run_regression(dest)
        checks = {f"{g}/{k}": pooled(res["rates"], g, k) for g, k in
                  (("paper", "top10"), ("everyday", "top10"), ("everyday", "top1"), ("hard", "top1"), ("tail", "tail"))} if res["rates"] else {}
        results[name] = {"what": "" if m is None else m.what, "file": None if m is None else m.path,
                         "required": m is None or m.required,
                         "caught": res["returncode"] != 0, **res, "pooled": checks}
        print(f"{name}: rc {res['returncode']}, failed {res['failed']}, {checks}, {res['seconds']} s", flush=True)
    report = {"format": "opgrasp.mutations/1", "machine": machine_info(), "results": results,
              "verdict": {"clean_passes": results["clean"]["returncode"] == 0,
                          "every_required_mutation_caught": all(r.get("caught") for k, r in results.items()
                                                                if k != "clean" and r["required"] and "pending" not in r),
                          "pending": [k for k, r in results.items() if "pending" in r]}}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "mutations.json").write_text(json.dumps(report, indent=1) + "\n")
    (out_dir / "mutations.md").write_text(render(report))
    return report


def render(r: dict) -> str:
    m = r["machine"]
    L = ["# Mutations of the CI regression (tests/test_regression.py)", "",
         f"Each change is applied to a copy of the tree and the regression runs there. CPU {m.get('cpu')} "
         f"({m.get('cores')} cores, shared: seconds are wall time under load). Clean passes: "
         f"**{r['verdict']['clean_passes']}**; every applicable mutation of issue 10 caught: "
         f"**{r['verdict']['every_required_mutation_caught']}**; pending: {', '.join(r['verdict']['pending']) or 'none'}. "
         "Rows marked (info) are not among issue 10's four and are shown for what they tell.", "",
         "| run | change | caught | failing checks | paper top-10 | everyday top-10 | everyday top-1 | hard top-1 | tail (float) | s |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for name, res in r["results"].items():
        if "pending" in res:
            L.append(f"| {name} | {res['what']} | pending: {res['pending']} | | | | | | | |")
            continue
        p = res["pooled"]
        cells = " | ".join(f"{a}/{n}" for a, n in (p.get(k, (0, 0)) for k in
                                                   ("paper/top10", "everyday/top10", "everyday/top1", "hard/top1", "tail/tail")))
        L.append(f"| {name}{'' if res['required'] else ' (info)'} | {res['what'] or 'none'} | {'yes' if res['caught'] else 'no'} | "
                 f"{', '.join(res['failed']) or '-'} | {cells} | {res['seconds']} |")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    out = Path(sys.argv[sys.argv.index("-o") + 1]) if "-o" in sys.argv else ROOT / "experiments" / "results" / "study"
    main(out)
