"""Runs the survivors of an earlier mutation run against today's tests.

A mutation run (``mutation/run.py --keep``) records every mutant and its outcome in its
cosmic-ray database. After tests are added for its survivors, this script answers "which of them
die now": it copies git HEAD (or the working tree) to a temporary folder, runs the module's
current stages of ``mutation/modules.toml`` once unmutated (they must pass; this warms the numba
cache), then applies each survivor's diff in turn, runs the stages as ``run.py`` does (per-mutant
numba cache, ``pytest -x`` per stage) and restores the file.

Usage::

    python mutation/recheck.py DB.sqlite [DB.sqlite ...] [--module src/sttrack/geometry/iou.py]
                               [--worktree] [--out FILE.json] [--jobs N]

Several databases (the shards of a ``run.py --jobs`` run) are rechecked together. ``--jobs N``
runs N processes, each on its own copy of the tree with every N-th survivor, and merges them.

``--module`` defaults to the module the database was made for. A survivor whose diff no longer
applies (the module changed since) is reported as such, not run, and so is one that
``run.py`` now counts as inert (a mutant in an annotation or numba's ``cache=`` flag).
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import tomllib

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run import REPO, copy_tree, inert_reason, inert_spans, mutant_command, run_baseline  # noqa: E402


def survivors(db: Path) -> list[dict[str, Any]]:
    """The surviving mutants of a cosmic-ray database: module, line, operator, diff."""
    with sqlite3.connect(db) as con:
        rows = con.execute(
            "select s.module_path, s.start_pos_row, s.start_pos_col, s.end_pos_row, "
            "s.end_pos_col, s.operator_name, r.diff from work_results r join mutation_specs s "
            "on r.job_id = s.job_id where r.test_outcome = 'SURVIVED' "
            "order by s.start_pos_row, s.operator_name").fetchall()
    return [{"module": m, "line": line, "span": ((line, col), (end_line, end_col)),
             "operator": op, "diff": diff.split("--- mutation diff ---\n", 1)[-1]}
            for m, line, col, end_line, end_col, op, diff in rows]


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("db", type=Path, nargs="+", help="cosmic-ray databases of a kept run")
    parser.add_argument("--module", default=None, help="the mutated module (default: the db's)")
    parser.add_argument("--worktree", action="store_true",
                        help="test against a copy of the working tree instead of git HEAD")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    parser.add_argument("--jobs", type=int, default=1, help="processes, each on its own tree")
    parser.add_argument("--shard", default="0/1", help=argparse.SUPPRESS)  # K/N, for --jobs
    args = parser.parse_args(argv)
    if args.jobs > 1:
        return _run_jobs(args)
    k, n = (int(x) for x in args.shard.split("/"))
    found = [s for db in args.db for s in survivors(db)][k::n]
    modules = {s["module"] for s in found}
    module = args.module or (modules.pop() if len(modules) == 1 else None)
    if module is None:
        parser.error("no survivors, or several modules: name --module")
    config = tomllib.loads((REPO / "mutation" / "modules.toml").read_text())
    stages = config["modules"][module]["stages"]
    results = []
    with tempfile.TemporaryDirectory(prefix="sttrack-recheck-") as tmp:
        tree, warm = Path(tmp) / "tree", Path(tmp) / "numba-warm"
        what = copy_tree(tree, args.worktree)
        cmd = mutant_command(tree, module, stages, warm)
        run_baseline(cmd, tree, module)
        pristine = (tree / module).read_bytes()
        spans = inert_spans(pristine.decode())
        for s in found:
            t0 = time.perf_counter()
            inert = inert_reason(spans, *s.pop("span"))
            if inert is not None:  # run.py no longer runs these (a database of an older run)
                results.append({**s, "outcome": f"inert ({inert})", "seconds": 0.0})
                continue
            patch = subprocess.run(["patch", "-p1", "--forward", "--silent"], cwd=tree,
                                   input=s["diff"], capture_output=True, text=True, check=False)
            if patch.returncode != 0:
                outcome = "diff does not apply"
            else:
                run = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, check=False)
                outcome = "killed" if run.returncode != 0 else "survived"
            (tree / module).write_bytes(pristine)
            for leftover in tree.rglob("*.orig"):
                leftover.unlink()
            results.append({**s, "outcome": outcome,
                            "seconds": round(time.perf_counter() - t0, 1)})
            print(f"{module}:{s['line']} {s['operator']}: {outcome}", file=sys.stderr)
    report = {"tree": what, "module": module, "db": [str(d) for d in args.db],
              "survivors": results,
              "killed": sum(r["outcome"] == "killed" for r in results),
              "survived": sum(r["outcome"] == "survived" for r in results)}
    if args.out is not None:
        part = args.out.with_name(args.out.name + ".tmp")
        part.write_text(json.dumps(report, indent=2) + "\n")
        part.replace(args.out)
    print(json.dumps({k: v for k, v in report.items() if k != "survivors"}))
    return 0


def _run_jobs(args: argparse.Namespace) -> int:
    """Runs ``args.jobs`` shards of the recheck in parallel and merges their reports."""
    if args.out is None:
        raise SystemExit("--jobs needs --out (each shard writes its part beside it)")
    parts = [args.out.with_name(f"{args.out.stem}.shard-{k}.json") for k in range(args.jobs)]
    extra = (["--module", args.module] if args.module else []) + \
        (["--worktree"] if args.worktree else [])
    procs = [subprocess.Popen([sys.executable, __file__, *map(str, args.db), *extra,
                               "--shard", f"{k}/{args.jobs}", "--out", str(parts[k])])
             for k in range(args.jobs)]
    if any(p.wait() for p in procs):
        return 1
    reports = [json.loads(p.read_text()) for p in parts]
    report = {**reports[0], "survivors": sorted(
        (s for r in reports for s in r["survivors"]), key=lambda s: (s["line"], s["operator"]))}
    for key in ("killed", "survived"):
        report[key] = sum(r[key] for r in reports)
    part = args.out.with_name(args.out.name + ".tmp")
    part.write_text(json.dumps(report, indent=2) + "\n")
    part.replace(args.out)
    print(json.dumps({k: v for k, v in report.items() if k != "survivors"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
