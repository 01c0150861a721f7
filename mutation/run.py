"""Mutation testing with cosmic-ray, on a temporary copy of the tree (``make mutate``).

For every module of ``mutation/modules.toml`` (or those named with ``--modules``):

1. the tree is copied to a temporary folder (git HEAD by default, the working tree with
   ``--worktree``); the checkout itself is never mutated, so others can keep working in it;
2. the module's tests run once unmutated (they must pass), which warms a numba cache and gives
   the time a mutant's run may take (``timeout-factor`` times that);
3. ``cosmic-ray init`` lists the mutants; those of the operator subset of ``modules.toml`` are
   kept (all but the excluded ones with ``--all-operators``), and ``--sample N`` keeps N of them,
   drawn with ``--seed`` (the rest are marked skipped);
4. ``cosmic-ray exec`` applies each mutant in the copy and runs the test stages through
   ``mutation/pytest_mutant.py`` (a per-mutant numba cache); ``--budget-min M`` stops a module's
   run after M minutes (the mutants not reached count as not run, the module file is restored);
5. the score (killed / (killed + survived)) and every survivor's diff are printed and written to
   ``--out`` (``mutation-report.json`` and ``.md``).

cosmic-ray, not mutmut: mutmut 3 runs mutants through trampolines (every function is replaced by
a dispatcher that numba cannot compile), while cosmic-ray writes each mutant into the source file,
which numba compiles like any other code.

Usage::

    python mutation/run.py [--modules src/sttrack/geometry/iou.py ...] [--sample N] [--seed S]
                           [--budget-min M] [--all-operators] [--worktree] [--out DIR] [--keep]
                           [--reuse DIR [--resume]] [--jobs N]

``--jobs N`` runs N processes, each on its own copy of the tree (and its own baseline and warm
numba cache) with every N-th mutant of each module; their reports (``--out``/shard-K) are
merged into ``--out``. Each job is one process running one mutant at a time, so ``--jobs 2``
uses both cores of an idle 2-core machine.

``--reuse DIR`` runs in the temporary folder a ``--keep`` run left (its tree and its warm numba
cache: the cache is keyed by the source files' paths, so only the same folder reuses it); it
implies ``--keep``. With ``--resume`` it goes on where that run stopped (a budget that ran out,
a killed run): the mutants already run keep their outcomes, the pending ones run, and the report
counts them all. A ``--jobs N`` run resumes one shard per folder, each with its own ``--reuse``.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

import tomllib

REPO = Path(__file__).resolve().parents[1]


def copy_tree(dest: Path, worktree: bool) -> str:
    """Copies the repository into ``dest``; returns a description of what was copied."""
    dest.mkdir(parents=True, exist_ok=True)
    if worktree:
        names = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=REPO,
                               check=True, capture_output=True).stdout.decode().split("\0")
        for name in filter(None, names):
            src = REPO / name
            if src.is_file():
                (dest / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dest / name)
        return "working tree of " + _head()
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=REPO, check=True,
                             capture_output=True).stdout
    with tempfile.TemporaryFile() as f:
        f.write(archive)
        f.seek(0)
        with tarfile.open(fileobj=f) as tar:
            tar.extractall(dest, filter="data")
    return "commit " + _head()


def _head() -> str:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, check=True,
                          capture_output=True, text=True).stdout.strip()


def importers(src_root: Path, module_path: str) -> list[str]:
    """The module and every module of the package that imports it, directly or not.

    Args:
        src_root: the ``src`` folder.
        module_path: ``src/sttrack/...py``.

    Returns:
        ``package_dir/stem`` names (``geometry/iou``), as pytest_mutant.py takes them.
    """
    files = {p: ".".join(p.relative_to(src_root).with_suffix("").parts)
             for p in src_root.rglob("*.py")}
    names = {n.removesuffix(".__init__"): p for p, n in files.items()}
    imported_by: dict[str, set[str]] = {}
    for path, name in files.items():
        name = name.removesuffix(".__init__")
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                    + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            for t in targets:
                while t and t not in names:
                    t = t.rsplit(".", 1)[0] if "." in t else ""
                if t:
                    imported_by.setdefault(t, set()).add(name)
    target = ".".join(Path(module_path).relative_to("src").with_suffix("").parts)
    seen, todo = {target}, [target]
    while todo:
        for parent in imported_by.get(todo.pop(), ()):
            if parent not in seen:
                seen.add(parent)
                todo.append(parent)
    out = []
    for name in sorted(seen):
        rel = names[name].relative_to(src_root).with_suffix("")
        out.append("/".join(rel.parts[-2:]))
    return out


JIT_DECORATORS = frozenset({"numba.njit", "numba.jit", "numba.vectorize", "numba.guvectorize",
                            "numba.cfunc", "numba.stencil", "njit", "jit", "vectorize",
                            "guvectorize", "cfunc", "stencil"})


def _bindings(node: ast.AST, package: str, names: set[str]) -> list[tuple[str, str]]:
    """(module of the package imported, name it binds) of one import statement."""
    def known(t: str) -> str:
        while t and t not in names:
            t = t.rsplit(".", 1)[0] if "." in t else ""
        return t
    out = []
    if isinstance(node, ast.Import):
        for a in node.names:  # "import a.b" binds "a", "import a.b as c" binds "c"
            out.append((known(a.name), a.asname or a.name.split(".")[0]))
    elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
            base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                            + ([base] if base else []))
        for a in node.names:
            out.append((known(f"{base}.{a.name}") or known(base), a.asname or a.name))
    return [(t, b) for t, b in out if t]


def compiled_dependents(src_root: Path, module_path: str) -> list[str]:
    """The module and the modules whose numba-compiled code can hold code of it.

    numba caches a compiled function with its compiled callees inside, keyed by its own file's
    stamp only: a cached caller keeps the callee it was compiled against. Such a caller is a
    ``numba.njit`` (or jit, vectorize, ...) function whose body names something imported from
    the module, or from any module that imports it, directly or not (a re-export, or a caller
    compiled against it, is reached that way). A module whose compiled code names none of these
    keeps its cache: it imports the module for Python-level calls only. ``*`` imports count as
    naming everything.

    Args:
        src_root: the ``src`` folder.
        module_path: ``src/sttrack/...py``.

    Returns:
        ``package_dir/stem`` names, as :func:`importers` and pytest_mutant.py take them.
    """
    files = {p: ".".join(p.relative_to(src_root).with_suffix("").parts).removesuffix(".__init__")
             for p in src_root.rglob("*.py")}
    paths = {n: p for p, n in files.items()}
    target = ".".join(Path(module_path).relative_to("src").with_suffix("").parts)
    by_short = {"/".join(paths[n].relative_to(src_root).with_suffix("").parts[-2:]): n
                for n in paths}
    assert len(by_short) == len(paths), "two modules share a package_dir/stem name"
    tainted = {by_short[s] for s in importers(src_root, module_path)}
    stale = {target}
    for name in tainted - {target}:
        path = paths[name]
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        tree = ast.parse(path.read_text())
        bound: set[str] = set()
        star = False
        for node in ast.walk(tree):
            for t, b in _bindings(node, package, set(paths)):
                if t in tainted:
                    star = star or b == "*"
                    bound.add(b)
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if not any(ast.unparse(d.func if isinstance(d, ast.Call) else d) in JIT_DECORATORS
                       for d in node.decorator_list):
                continue
            used = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
            if star or used & bound:
                stale.add(name)
                break
    return sorted("/".join(paths[n].relative_to(src_root).with_suffix("").parts[-2:])
                  for n in stale)


def _kill_tests_in(tree: Path) -> None:
    """Kills the process group of every process working in ``tree`` (Linux ``/proc``).

    cosmic-ray starts each mutant's test command in a session of its own, so stopping
    ``cosmic-ray exec`` leaves the running tests behind; they are found by their working folder.
    """
    for cwd in Path("/proc").glob("[0-9]*/cwd"):
        try:
            if Path(os.readlink(cwd)) == tree and int(cwd.parent.name) != os.getpid():
                os.killpg(os.getpgid(int(cwd.parent.name)), 9)
        except OSError:
            continue  # gone, or not ours


def _run(cmd: list[str], cwd: Path, **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, text=True, capture_output=True, check=False, **kw)


def mutant_command(tree: Path, module: str, stages: list[list[str]], warm: Path) -> list[str]:
    """The command every mutant of ``module`` is tested with (run in ``tree``).

    Its stages run through ``mutation/pytest_mutant.py``, with a per-mutant numba cache copied
    from ``warm`` minus the entries of the module and of the modules whose compiled code can
    hold code of it (:func:`compiled_dependents`).
    """
    tests = [t for stage in stages for t in [*stage, "+"]][:-1]
    return [sys.executable, "mutation/pytest_mutant.py", "--warm", str(warm), "--stale",
            *compiled_dependents(tree / "src", module), "--", *tests]


def run_baseline(cmd: list[str], tree: Path, module: str) -> float:
    """Runs the mutants' command unmutated; returns its seconds.

    It fills the warm numba cache and times the stages. A failure stops the run: a broken command
    would kill every mutant.
    """
    t0 = time.perf_counter()
    check = _run(cmd, tree, env={**os.environ, "MUTATION_BASELINE": "1"})
    if check.returncode != 0:
        raise SystemExit(f"{module}: the tests fail unmutated:\n"
                         f"{(check.stdout + check.stderr)[-3000:]}")
    return time.perf_counter() - t0


def selected(operator: str, occurrence: int, settings: dict[str, Any], all_operators: bool) -> bool:
    """Whether a mutant of ``operator`` (its ``occurrence``-th in the module) is in the run."""
    if operator.startswith(tuple(settings.get("exclude-operators", ()))):
        return False
    if all_operators:
        return True
    if operator not in settings.get("operators", ()):
        return False
    # NumberReplacer's occurrences alternate between its offsets +1 (even) and -1 (odd)
    return not (operator == "core/NumberReplacer" and settings.get("number-offsets") == "+1"
                and occurrence % 2 == 1)


def inert_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int], str]]:
    """Spans of ``source`` where a mutant cannot change behaviour, by construction.

    - Annotations (of arguments, returns and annotated assignments): the mutated modules use
      ``from __future__ import annotations``, so annotations are strings nobody evaluates (an
      ``int | None`` turned into ``int & None`` is never computed).
    - The ``cache=`` argument of a ``numba.njit`` / ``numba.jit`` decorator: it decides whether a
      compiled function is stored on disk, not what it computes (as ``core/RemoveDecorator``,
      excluded in ``modules.toml``).

    Args:
        source: a module's text.

    Returns:
        ((first line, first column), (last line, end column), reason) per span; lines from 1,
        columns from 0, as cosmic-ray's mutation positions.
    """
    tree = ast.parse(source)
    if not any(isinstance(n, ast.ImportFrom) and n.module == "__future__"
               and any(a.name == "annotations" for a in n.names) for n in tree.body):
        annotations: list[ast.expr] = []
    else:
        annotations = []
        for node in ast.walk(tree):
            if isinstance(node, ast.arg) and node.annotation is not None:
                annotations.append(node.annotation)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns:
                annotations.append(node.returns)
            elif isinstance(node, ast.AnnAssign):
                annotations.append(node.annotation)
    spans = [((a.lineno, a.col_offset), (a.end_lineno or a.lineno, a.end_col_offset or 0),
              "annotation") for a in annotations]
    for node in ast.walk(tree):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for deco in node.decorator_list:
            if isinstance(deco, ast.Call) and ast.unparse(deco.func) in (
                    "numba.njit", "numba.jit", "njit", "jit"):
                for kw in deco.keywords:
                    if kw.arg == "cache":
                        v = kw.value
                        spans.append(((v.lineno, v.col_offset),
                                      (v.end_lineno or v.lineno, v.end_col_offset or 0),
                                      "numba cache flag"))
    return spans


def inert_reason(spans: list[tuple[tuple[int, int], tuple[int, int], str]],
                 start: tuple[int, int], end: tuple[int, int]) -> str | None:
    """The reason of the inert span holding the mutated text ``start``..``end``, if any."""
    for lo, hi, reason in spans:
        if lo <= tuple(start) and tuple(end) <= hi:
            return reason
    return None


def mutate_module(tree: Path, module: str, stages: list[list[str]], settings: dict[str, Any],
                  sample: int | None, seed: int, warm: Path, all_operators: bool = False,
                  budget_s: float | None = None,
                  shard: tuple[int, int] = (0, 1), resume: bool = False) -> dict[str, Any]:
    """Runs one module's mutants; returns its counts and survivors.

    ``shard`` (k, n) runs only the k-th of n interleaved parts of the selected mutants (in
    position order), so that n processes can share a module (``--jobs``). ``resume`` goes on
    with the mutants an earlier run of this tree left pending (its database, its selection and
    its test command as they are; the baseline is not run again).
    """
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    bin_dir = Path(sys.executable).parent
    slug = module.replace("/", "_").removesuffix(".py")
    cfg = tree / f".mutation-{slug}.toml"
    db = tree / f".mutation-{slug}.sqlite"
    # the unmutated module, kept beside the database: a run killed without its clean-up (SIGKILL,
    # a lost machine) leaves its last mutant in the file, and a resumed run must not take that
    # for the original (every later mutant would be a double one)
    original = tree / f".mutation-{slug}.pristine"
    if resume:
        if not (cfg.is_file() and db.is_file() and original.is_file()):
            raise SystemExit(f"{module}: nothing to resume: no {db.name} and {original.name} "
                             f"in {tree}")
        (tree / module).write_bytes(original.read_bytes())
        baseline_s = sum(json.loads((warm / "stage-seconds.json").read_text()))
    else:
        original.write_bytes((tree / module).read_bytes())
        test_cmd = mutant_command(tree, module, stages, warm)
        baseline_s = run_baseline(test_cmd, tree, module)
        timeout = settings.get("timeout-factor", 4.0) * baseline_s + 60.0
        cfg.write_text(
            "[cosmic-ray]\n"
            f"module-path = {json.dumps(module)}\n"
            f"timeout = {timeout:.0f}\n"
            "excluded-modules = []\n"
            f"test-command = {json.dumps(' '.join(test_cmd))}\n"
            "[cosmic-ray.distributor]\nname = \"local\"\n")
        init = _run([str(bin_dir / "cosmic-ray"), "init", str(cfg), str(db)], tree)
        if init.returncode != 0:
            raise SystemExit(f"{module}: cosmic-ray init failed:\n{init.stderr[-3000:]}")
    with use_db(str(db), WorkDB.Mode.open) as work_db:
        if resume:  # the selection is the earlier run's: every mutant it did not mark skipped
            skipped = {item.job_id for item, result in work_db.completed_work_items
                       if result.worker_outcome is WorkerOutcome.SKIPPED}
        items = [*work_db.pending_work_items,
                 *(item for item, _ in work_db.completed_work_items)] if resume else \
            list(work_db.pending_work_items)
        # pending_work_items comes in a random order: sorted, a seeded sample is reproducible
        items = sorted(items, key=lambda i: [(m.start_pos, m.operator_name, m.occurrence)
                                             for m in i.mutations])
        keep = [i for i in items if all(selected(m.operator_name, m.occurrence, settings,
                                                 all_operators) for m in i.mutations)]
        n_excluded = len(items) - len(keep)
        spans = inert_spans((tree / module).read_text())
        inert: dict[str, int] = {}
        for i in list(keep):
            reason = next(filter(None, (inert_reason(spans, m.start_pos, m.end_pos)
                                        for m in i.mutations)), None)
            if reason is not None:
                inert[reason] = inert.get(reason, 0) + 1
                keep.remove(i)
        n_subset = len(keep)
        if sample is not None and sample < len(keep):
            keep = random.Random(f"{seed}:{module}").sample(keep, sample)
        keep = keep[shard[0]::shard[1]]
        kept = {i.job_id for i in keep}
        if resume:
            kept = {i.job_id for i in items} - skipped
        else:
            for item in items:
                if item.job_id not in kept:
                    work_db.set_result(item.job_id,
                                       WorkResult(worker_outcome=WorkerOutcome.SKIPPED,
                                                  output="not sampled or excluded"))
    t0 = time.perf_counter()
    pristine = original.read_bytes()
    ex = subprocess.Popen([str(bin_dir / "cosmic-ray"), "exec", str(cfg), str(db)], cwd=tree,
                          text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _, err = ex.communicate(timeout=budget_s)
        if ex.returncode != 0:
            raise SystemExit(f"{module}: cosmic-ray exec failed:\n{err[-3000:]}")
        stopped = False
    except subprocess.TimeoutExpired:
        stopped = True  # the budget ran out; the mutants not reached stay pending
        ex.kill()
        ex.communicate()
        _kill_tests_in(tree)
    finally:
        (tree / module).write_bytes(pristine)  # a stopped exec leaves its mutant in place
    seconds = time.perf_counter() - t0
    killed = survived = incompetent = 0
    survivors = []
    with use_db(str(db), WorkDB.Mode.open) as work_db:
        for item, result in work_db.completed_work_items:
            if item.job_id not in kept:
                continue
            if result.worker_outcome is not WorkerOutcome.NORMAL:
                incompetent += 1
            elif result.is_killed:
                killed += 1
            else:
                survived += 1
                m = item.mutations[0]
                survivors.append({"operator": m.operator_name, "line": m.start_pos[0],
                                  "diff": result.diff})
    scored = killed + survived
    return {"module": module, "stages": stages, "mutants": len(items), "excluded": n_excluded,
            "in_subset": n_subset, "inert": inert, "sampled": len(kept),
            "run": killed + survived + incompetent,
            "budget_ran_out": stopped, "killed": killed, "survived": survived,
            "not_run_or_error": incompetent,
            "score": killed / scored if scored else None, "baseline_s": round(baseline_s, 1),
            "seconds": round(seconds, 1), "survivors": sorted(survivors, key=lambda s: s["line"])}


def merge(reports: list[dict[str, Any]]) -> dict[str, Any]:
    """One report from the reports of the shards of one run (``--jobs``)."""
    out = {**reports[0], "modules": []}
    for parts in zip(*(r["modules"] for r in reports), strict=True):
        m = {**parts[0]}
        for key in ("sampled", "run", "killed", "survived", "not_run_or_error"):
            m[key] = sum(p[key] for p in parts)
        m["budget_ran_out"] = any(p["budget_ran_out"] for p in parts)
        m["seconds"] = max(p["seconds"] for p in parts)
        m["baseline_s"] = max(p["baseline_s"] for p in parts)
        scored = m["killed"] + m["survived"]
        m["score"] = m["killed"] / scored if scored else None
        m["survivors"] = sorted((s for p in parts for s in p["survivors"]),
                                key=lambda s: (s["line"], s["operator"]))
        out["modules"].append(m)
    return out


def _write_report(report: dict[str, Any], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in (("mutation-report.json", json.dumps(report, indent=2) + "\n"),
                       ("mutation-report.md", markdown(report))):
        part = out / f".{name}.tmp"
        part.write_text(text)
        part.replace(out / name)


def _run_jobs(argv: list[str], jobs: int, out: Path) -> int:
    """Runs ``jobs`` shards of this command line in parallel and merges their reports."""
    procs = [subprocess.Popen([sys.executable, __file__, *argv, "--shard", f"{k}/{jobs}",
                               "--out", str(out / f"shard-{k}")]) for k in range(jobs)]
    codes = [p.wait() for p in procs]
    if any(codes):
        return max(codes)
    reports = [json.loads((out / f"shard-{k}" / "mutation-report.json").read_text())
               for k in range(jobs)]
    report = merge(reports)
    report["jobs"] = jobs
    _write_report(report, out)
    print(markdown(report))
    return 0


def markdown(report: dict[str, Any]) -> str:
    """The report as Markdown: a score table, then each survivor's diff."""
    lines = [f"Mutation run on the {report['tree']}, operators: {report['operators']}, sample "
             f"{report['sample'] or 'all'} (seed {report['seed']}).", "",
             "| module | mutants generated | in the operator set | inert (not run) | sampled | run "
             "| killed | survived | score |", "|---|---|---|---|---|---|---|---|---|"]
    for m in report["modules"]:
        score = "-" if m["score"] is None else f"{100 * m['score']:.1f} %"
        inert = ", ".join(f"{n} {why}" for why, n in sorted(m.get("inert", {}).items())) or "0"
        lines.append(f"| {m['module']} | {m['mutants']} | {m['in_subset']} | {inert} | "
                     f"{m['sampled']} | {m['run']} | {m['killed']} | {m['survived']} | {score} |")
    for m in report["modules"]:
        for s in m["survivors"]:
            lines += ["", f"Survivor {m['module']}:{s['line']} ({s['operator']}):", "```diff",
                      (s["diff"] or "").strip(), "```"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modules", nargs="*", default=None, help="module paths (default: all)")
    parser.add_argument("--sample", type=int, default=None, help="mutants per module")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample")
    parser.add_argument("--budget-min", type=float, default=None,
                        help="stop each module's mutants after this many minutes")
    parser.add_argument("--all-operators", action="store_true",
                        help="every cosmic-ray operator (but the excluded ones), not the subset")
    parser.add_argument("--worktree", action="store_true",
                        help="mutate a copy of the working tree instead of git HEAD")
    parser.add_argument("--out", type=Path, default=Path("mutation-report"), help="report folder")
    parser.add_argument("--keep", action="store_true", help="keep the temporary copy")
    parser.add_argument("--reuse", type=Path, default=None,
                        help="the temporary folder of an earlier --keep run, reused as it is")
    parser.add_argument("--resume", action="store_true",
                        help="with --reuse: go on with the mutants that run left pending")
    parser.add_argument("--jobs", type=int, default=1,
                        help="processes, each on its own copy of the tree and a share of every "
                             "module's mutants (reports merged in --out)")
    parser.add_argument("--shard", default="0/1", help=argparse.SUPPRESS)  # K/N, for --jobs
    args = parser.parse_args(argv)
    if args.resume and args.reuse is None:
        parser.error("--resume needs --reuse DIR (the folder of the run to go on with)")
    if args.jobs > 1:
        if args.reuse is not None:
            parser.error("--jobs does not combine with --reuse (each job has its own tree)")
        rest = list(sys.argv[1:] if argv is None else argv)
        for flag in ("--jobs", "--out"):  # each shard gets its own --out
            while flag in rest:
                i = rest.index(flag)
                del rest[i:i + 2]
            rest = [a for a in rest if not a.startswith(flag + "=")]
        return _run_jobs(rest, args.jobs, args.out)
    try:
        k, n = (int(x) for x in args.shard.split("/"))
    except ValueError:
        parser.error("--shard is K/N")
    if not 0 <= k < n:
        parser.error("--shard is K/N with 0 <= K < N")
    config = tomllib.loads((REPO / "mutation" / "modules.toml").read_text())
    modules = args.modules or list(config["modules"])
    unknown = [m for m in modules if m not in config["modules"]]
    if unknown:
        parser.error(f"not in mutation/modules.toml: {', '.join(unknown)}")
    tmp = args.reuse or Path(tempfile.mkdtemp(prefix="sttrack-mutation-"))
    args.keep = args.keep or args.reuse is not None
    try:
        tree = tmp / "tree"
        if args.resume:
            what = "kept tree of an earlier run, resumed"
        elif args.reuse:
            what = "kept tree of an earlier run"
            for module in modules:  # a killed run may have left a mutant in the file
                slug = module.replace("/", "_").removesuffix(".py")
                if (tree / f".mutation-{slug}.pristine").is_file():
                    (tree / module).write_bytes((tree / f".mutation-{slug}.pristine").read_bytes())
            for stale in tree.glob(".mutation-*"):
                stale.unlink()
        else:
            what = copy_tree(tree, args.worktree)
        shutil.copytree(REPO / "mutation", tree / "mutation", dirs_exist_ok=True)  # this runner
        print(f"mutating a copy of the {what} in {tree}", file=sys.stderr)
        report: dict[str, Any] = {"tree": what, "sample": args.sample, "seed": args.seed,
                                  "operators": "all" if args.all_operators else "subset",
                                  "modules": []}
        args.out.mkdir(parents=True, exist_ok=True)
        for module in modules:
            print(f"{module}: ...", file=sys.stderr)
            result = mutate_module(tree, module, config["modules"][module]["stages"],
                                   config.get("settings", {}), args.sample, args.seed,
                                   tmp / "numba-warm", args.all_operators,
                                   None if args.budget_min is None else 60 * args.budget_min,
                                   (k, n), resume=args.resume)
            report["modules"].append(result)
            score = "-" if result["score"] is None else f"{100 * result['score']:.0f} %"
            print(f"{module}: {result['killed']} killed, {result['survived']} survived of "
                  f"{result['run']} run ({result['sampled']} sampled, {result['in_subset']} in "
                  f"the operator set, {result['mutants']} generated): {score} "
                  f"({result['seconds']:.0f} s)", file=sys.stderr)
            _write_report(report, args.out)
        print(markdown(report))
    finally:
        if args.keep:
            print(f"kept {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
