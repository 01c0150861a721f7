"""mutation/run.py's choice of mutants: the operator subset and the inert spans it never runs."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runner():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("mutation_run", ROOT / "mutation" / "run.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["mutation_run"] = module
    spec.loader.exec_module(module)
    return module


SOURCE = '''from __future__ import annotations
import numba

@numba.njit(cache=True, fastmath=False)
def f(x: int | None, y: float = 1 + 2) -> tuple[int, ...] | None:
    z: int | float = x | 1
    return z
'''


def _pos(line: int, text: str, needle: str, nth: int = 0) -> tuple[tuple[int, int], tuple[int, int]]:
    row = text.splitlines()[line - 1]
    col = -1
    for _ in range(nth + 1):
        col = row.index(needle, col + 1)
    return (line, col), (line, col + len(needle))


def test_annotations_and_the_numba_cache_flag_are_inert(runner) -> None:  # type: ignore[no-untyped-def]
    spans = runner.inert_spans(SOURCE)
    reason = lambda line, needle, nth=0: runner.inert_reason(spans, *_pos(line, SOURCE, needle, nth))  # noqa: E731
    assert reason(4, "True") == "numba cache flag"
    assert reason(4, "False") is None          # fastmath changes results: it is mutated
    assert reason(5, "|") == "annotation"       # int | None
    assert reason(5, "|", 1) == "annotation"    # the return annotation's
    assert reason(5, "+") is None               # a default value is code
    assert reason(5, "1") is None
    assert reason(6, "|") == "annotation"       # z: int | float
    assert reason(6, "|", 1) is None            # ... = x | 1 is code
    assert reason(6, "1") is None


def test_annotations_are_code_without_the_future_import(runner) -> None:  # type: ignore[no-untyped-def]
    source = SOURCE.split("\n", 1)[1]
    spans = runner.inert_spans(source)
    assert runner.inert_reason(spans, *_pos(4, source, "|")) is None
    assert runner.inert_reason(spans, *_pos(3, source, "True")) == "numba cache flag"


def test_the_mutated_modules_use_postponed_annotations(runner) -> None:  # type: ignore[no-untyped-def]
    """The annotation rule holds only under ``from __future__ import annotations``."""
    import tomllib
    modules = tomllib.loads((ROOT / "mutation" / "modules.toml").read_text())["modules"]
    for module in modules:
        spans = runner.inert_spans((ROOT / module).read_text())
        assert any(reason == "annotation" for *_, reason in spans), module


def test_operator_subset(runner) -> None:  # type: ignore[no-untyped-def]
    settings = {"operators": ["core/NumberReplacer", "core/ReplaceAndWithOr"],
                "number-offsets": "+1", "exclude-operators": ["core/RemoveDecorator"]}
    assert runner.selected("core/ReplaceAndWithOr", 3, settings, False)
    assert not runner.selected("core/ReplaceOrWithAnd", 0, settings, False)
    assert runner.selected("core/ReplaceOrWithAnd", 0, settings, True)
    assert runner.selected("core/NumberReplacer", 4, settings, False)      # n + 1
    assert not runner.selected("core/NumberReplacer", 5, settings, False)  # n - 1
    assert not runner.selected("core/RemoveDecorator", 0, settings, True)


def test_shard_reports_merge_into_one(runner) -> None:  # type: ignore[no-untyped-def]
    def part(killed: int, survived: int, lines: list[int], ran_out: bool, seconds: float) -> dict:
        return {"tree": "commit x", "modules": [{
            "module": "m.py", "mutants": 50, "in_subset": 20, "inert": {"annotation": 3},
            "sampled": 10, "run": killed + survived + 1, "killed": killed, "survived": survived,
            "not_run_or_error": 1, "budget_ran_out": ran_out, "seconds": seconds,
            "baseline_s": seconds / 10, "score": None,
            "survivors": [{"line": n, "operator": "op", "diff": ""} for n in lines]}]}
    merged = runner.merge([part(6, 2, [9, 3], False, 100.0), part(7, 1, [5], True, 80.0)])
    m = merged["modules"][0]
    assert (m["mutants"], m["in_subset"], m["inert"]) == (50, 20, {"annotation": 3})
    assert (m["sampled"], m["run"], m["killed"], m["survived"], m["not_run_or_error"]) == \
        (20, 18, 13, 3, 2)
    assert m["score"] == 13 / 16
    assert m["budget_ran_out"] and m["seconds"] == 100.0
    assert [s["line"] for s in m["survivors"]] == [3, 5, 9]


def test_recheck_reads_the_survivors_of_a_database(tmp_path: Path) -> None:
    import sqlite3
    spec = importlib.util.spec_from_file_location("mutation_recheck", ROOT / "mutation" / "recheck.py")
    assert spec is not None and spec.loader is not None
    recheck = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recheck)
    db = tmp_path / "run.sqlite"
    with sqlite3.connect(db) as con:
        con.execute("create table mutation_specs (module_path, operator_name, operator_args, "
                    "occurrence, start_pos_row, start_pos_col, end_pos_row, end_pos_col, "
                    "definition_name, job_id)")
        con.execute("create table work_results (worker_outcome, output, test_outcome, diff, job_id)")
        for job, row, outcome in (("a", 12, "SURVIVED"), ("b", 3, "KILLED"), ("c", 7, "SURVIVED")):
            con.execute("insert into mutation_specs values (?, ?, '{}', 0, ?, 4, ?, 5, 'f', ?)",
                        ("m.py", "core/X", row, row, job))
            con.execute("insert into work_results values ('NORMAL', '', ?, ?, ?)",
                        (outcome, f"--- mutation diff ---\n--- a/m.py\n+++ b/m.py\n@@ {row}", job))
    found = recheck.survivors(db)
    assert [s["line"] for s in found] == [7, 12]
    assert found[0]["span"] == ((7, 4), (7, 5))
    assert found[0]["diff"].startswith("--- a/m.py") and "mutation diff" not in found[0]["diff"]


def test_a_stage_past_its_limit_is_stopped_and_counts_as_killed(tmp_path: Path) -> None:
    import json
    import time
    spec = importlib.util.spec_from_file_location("pytest_mutant", ROOT / "mutation" / "pytest_mutant.py")
    assert spec is not None and spec.loader is not None
    mutant = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mutant)
    assert mutant.stage_limits(tmp_path) == []  # no baseline recorded: no limit
    (tmp_path / mutant.STAGE_TIMES).write_text(json.dumps([10.0, 100.0]))
    assert mutant.stage_limits(tmp_path, factor=4.0) == [100.0, 460.0]
    sleeper = [sys.executable, "-c", "import subprocess, sys, time; "
               "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
               "time.sleep(60)"]
    t0 = time.perf_counter()
    assert mutant.run_stage(sleeper, dict(os.environ), 1.0) == 124
    assert time.perf_counter() - t0 < 30
    assert mutant.run_stage([sys.executable, "-c", "raise SystemExit(3)"], dict(os.environ), 30.0) == 3


TINY = '''def clip(x, lo, hi):
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


def double(x):
    return x * 2
'''

TINY_TESTS = '''from tinypkg.tiny import clip, double


def test_clip():
    assert (clip(0, 1, 3), clip(5, 1, 3), clip(2, 1, 3)) == (1, 3, 2)


def test_double():
    assert double(2) == 4
'''


def test_a_stopped_run_resumes_with_the_pending_mutants_only(runner, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A run cut short goes on with --resume: finished mutants keep their outcomes."""
    import shutil
    import sqlite3

    import tomllib
    tree = tmp_path / "tree"
    (tree / "src" / "tinypkg").mkdir(parents=True)
    (tree / "src" / "tinypkg" / "__init__.py").write_text("")
    (tree / "src" / "tinypkg" / "tiny.py").write_text(TINY)
    (tree / "tests").mkdir()
    (tree / "tests" / "test_tiny.py").write_text(TINY_TESTS)
    (tree / "mutation").mkdir()
    shutil.copy(ROOT / "mutation" / "pytest_mutant.py", tree / "mutation")
    settings = tomllib.loads((ROOT / "mutation" / "modules.toml").read_text())["settings"]
    module, stages, warm = "src/tinypkg/tiny.py", [["tests/test_tiny.py"]], tmp_path / "warm"
    first = runner.mutate_module(tree, module, stages, settings, None, 0, warm)
    # x < lo -> x <= lo and x > hi -> x >= hi return the bound that equals x: equivalent
    assert (first["in_subset"], first["run"], first["killed"], first["survived"]) == (4, 4, 2, 2)
    assert sorted(s["line"] for s in first["survivors"]) == [2, 4]
    # cut short: one killed and one surviving mutant lose their outcomes (pending again), and
    # the tests no longer kill anything, so only a mutant that runs again can change outcome
    db = tree / ".mutation-src_tinypkg_tiny.sqlite"
    with sqlite3.connect(db) as con:
        rows = con.execute("select job_id, test_outcome from work_results").fetchall()
        pending = [next(j for j, o in rows if o == "KILLED"), next(j for j, o in rows if o == "SURVIVED")]
        con.executemany("delete from work_results where job_id = ?", [(j,) for j in pending])
    (tree / "tests" / "test_tiny.py").write_text("def test_nothing():\n    pass\n")
    # a run killed without its clean-up leaves its mutant in the file: not the original
    (tree / "src" / "tinypkg" / "tiny.py").write_text(TINY.replace("x * 2", "x * 3"))
    resumed = runner.mutate_module(tree, module, stages, settings, None, 0, warm, resume=True)
    assert (resumed["in_subset"], resumed["run"], resumed["killed"], resumed["survived"]) == \
        (4, 4, 1, 3)
    # the two re-run mutants are single mutants of the original, not of the left-over one
    removed = [line[1:] for s in resumed["survivors"] for line in s["diff"].splitlines()
               if line.startswith("-") and not line.startswith("---")]
    assert len(removed) == 3 and all(line in TINY.splitlines() for line in removed)
    assert (tree / "src" / "tinypkg" / "tiny.py").read_text() == TINY
    with pytest.raises(SystemExit, match="nothing to resume"):
        runner.mutate_module(tmp_path / "empty", module, stages, settings, None, 0, warm,
                             resume=True)


def test_only_compiled_callers_lose_their_numba_cache(runner, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A module whose numba code calls the mutated one (directly, via a re-export or a compiled
    caller) is recompiled; one that calls it from Python only keeps its cache."""
    pkg = tmp_path / "src" / "pkg"
    pkg.mkdir(parents=True)
    files = {
        "__init__.py": "from pkg.a import f as exported\n",
        "a.py": "import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x + 1\n",
        # compiled code calling f: stale
        "b.py": "import numba\nfrom pkg.a import f\n\n@numba.njit(cache=True)\ndef g(x):\n"
                "    return f(x)\n",
        # f called from Python, compiled code of its own: keeps its cache
        "c.py": "import numba\nfrom pkg.a import f\n\n@numba.njit(cache=True)\ndef h(x):\n"
                "    return x * 2\n\ndef py(x):\n    return f(h(x))\n",
        # compiled caller of b's compiled caller, through a module alias: stale
        "d.py": "import numba\nfrom pkg import b as bee\n\n@numba.njit\ndef k(x):\n"
                "    return bee.g(x)\n",
        # the package's re-export of f, called from compiled code: stale
        "e.py": "from numba import njit\nfrom pkg import exported\n\n@njit\ndef m(x):\n"
                "    return exported(x)\n",
        # a name shadowing nothing imported from the tainted modules: keeps its cache
        "f.py": "import numba\nimport numpy as np\nfrom pkg import c\n\n@numba.njit\ndef n(x):\n"
                "    return np.sqrt(x)\n",
        # does not import a at all
        "g.py": "import numba\n\n@numba.njit\ndef f(x):\n    return x\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    stale = runner.compiled_dependents(tmp_path / "src", "src/pkg/a.py")
    assert stale == ["pkg/a", "pkg/b", "pkg/d", "pkg/e"]
    assert "pkg/c" in runner.importers(tmp_path / "src", "src/pkg/a.py")  # the old, wider rule
    # the real tree: the KF calls association's kernels from Python, so its cache stays warm
    src = ROOT / "src"
    assert runner.compiled_dependents(src, "src/sttrack/tracking/association.py") == \
        ["tracking/association"]
    assert "tracking/association" in runner.compiled_dependents(src, "src/sttrack/geometry/iou.py")
