"""Seeded fuzzing of the command line: no traceback, no hang, no file changed outside what the
command writes, for a few hundred generated task files, corrupted data files and odd options
and paths. The cases, the sandbox and the verdicts are in ``tests/fuzzing.py``.

Each case is one parametrized test whose id names it (``task-val-semantic-arms.right[1].repeat=0``,
``data-recording-fifo-left-grasp_eggplant-learn``, ``opt-run-out-dot``); a failure says the case, the
command line, the verdict and the first line of the traceback or what changed. A table of the
counts per group (tried, clean errors, accepted, tracebacks, hangs, ...) is printed at the end
of the module (``pytest -q tests/test_fuzz.py``; ``-s`` also shows each case's line).

Standalone, without pytest: ``python tests/test_fuzz.py [ID-SUBSTRING ...] [--keep]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fuzzing

GROUPS = fuzzing.all_cases()


@pytest.fixture(scope="module")
def fuzz_cache(tmp_path_factory):
    cache = fuzzing.Cache(tmp_path_factory.mktemp("fuzz-cache"))
    yield cache
    cache.close()


def _check(case: fuzzing.Case, tmp_path: Path, cache: fuzzing.Cache, request) -> None:
    """Runs one case; its outcome goes into the test's report, from which conftest.py prints the
    table at the end (on the controlling process too when the suite runs on several workers)."""
    outcome = fuzzing.run_case(case, tmp_path / "case", cache)
    request.node.user_properties.append(("dmpctl-fuzz", outcome.as_property()))
    print(f"{outcome.verdict:9} {outcome.seconds:5.1f} s  {case.id}: {case.shown()}  {outcome.detail}")
    assert outcome.ok, outcome.explain()


def _ids(cases):
    return [case.id for case in cases]


def _params(cases):
    """The cases as pytest parameters, those that simulate a whole task marked slow (the
    project's fast lane, -m 'not slow', leaves them out; CI runs everything)."""
    return [pytest.param(case, id=case.id, marks=[pytest.mark.slow] if case.slow else []) for case in cases]


@pytest.mark.parametrize("case", _params(GROUPS["task-files"]))
def test_task_file(case, tmp_path, fuzz_cache, request):
    """dmpctl validate of a mutated task file (or an odd path as the task file)."""
    _check(case, tmp_path, fuzz_cache, request)


@pytest.mark.parametrize("case", _params(GROUPS["data-files"]))
def test_data_file(case, tmp_path, fuzz_cache, request):
    """learn / plot / run with one recording, primitives file or run file corrupted."""
    _check(case, tmp_path, fuzz_cache, request)


@pytest.mark.parametrize("case", _params(GROUPS["options"]))
def test_option(case, tmp_path, fuzz_cache, request):
    """Odd option values and output paths of run, plot, import, learn and record."""
    _check(case, tmp_path, fuzz_cache, request)


def test_the_suite_is_a_few_hundred_seeded_cases():
    """A few hundred cases, the same ones (ids and contents) in another process with another
    hash seed: a failing case can be run again by its id."""
    import os
    import subprocess

    counts = {group: len(cases) for group, cases in GROUPS.items()}
    assert sum(counts.values()) >= 300 and min(counts.values()) >= 100, counts
    code = "import sys; sys.path.insert(0, sys.argv[1]); import fuzzing; print(fuzzing.cases_digest(fuzzing.all_cases()))"
    env = dict(os.environ, PYTHONHASHSEED="12345")
    other = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True, text=True, env=env, check=True)
    assert other.stdout.strip() == fuzzing.cases_digest(GROUPS)


def test_the_harness_sees_tracebacks_hangs_and_changed_files(tmp_path, fuzz_cache):
    """The verdicts and the snapshot comparison themselves (a harness that sees nothing passes)."""
    inv = fuzzing.Invocation
    assert fuzzing.classify("validate", inv(2, "", "error: t.yaml:3: name: expected text\nt.yaml:9: x: unknown key\n"))[0] == "clean"
    assert fuzzing.classify("run", inv(2, "", "Usage: dmpctl run [OPTIONS] TASK\nTry 'dmpctl run --help'\n\nError: Invalid value\n"))[0] == "clean"
    assert fuzzing.classify("run", inv(1, "task failed", "run stopped: ...\n"))[0] == "clean"
    assert fuzzing.classify("learn", inv(1, "", "oops\n"))[0] == "unclean"
    assert fuzzing.classify("validate", inv(2, "", "Warning: something\nerror: x\n"))[0] == "unclean"
    assert fuzzing.classify("validate", inv(2, "", "error: " + "a, " * 2000 + "\n"))[0] == "unclean"
    assert fuzzing.classify("validate", inv(0, "ok\n", ""))[0] == "accepted"
    assert fuzzing.classify("validate", inv(1, "", "", exception=ValueError("boom")))[0] == "traceback"
    assert fuzzing.classify("validate", inv(2, "", "Traceback (most recent call last):\n  File \"x\", line 1, in f\nKeyError: 1\n"))[0] == "traceback"
    assert fuzzing.classify("validate", inv(None, "", "", timed_out=True))[0] == "hang"
    assert fuzzing.classify("validate", inv(-11, "", "", signal=11))[0] == "crash"

    base = tmp_path / "snap"
    work = fuzzing.make_work(base, data=True, cache=fuzz_cache)
    before = fuzzing.snapshot(base)
    (work.root / "notes.txt").write_text("changed\n")
    (work.root / "docs" / "index.md").unlink()
    (work.primitives / "new.npz").write_bytes(b"x")
    found = dict(fuzzing.changes(before, fuzzing.snapshot(base)))
    assert found == {"work/notes.txt": "modified", "work/docs/index.md": "removed", "work/tasks/cut_eggplant/primitives/new.npz": "added"}
    assert fuzzing._allowed("work/tasks/cut_eggplant/primitives/new.npz", "added", ["work/tasks/cut_eggplant/primitives"], False)
    assert not fuzzing._allowed("work/notes.txt", "modified", ["work/tasks/cut_eggplant/primitives"], False)
    assert not fuzz_cache.shared_changed()  # the hard-linked data was not written through

    # time limits: in-process (SIGALRM) and in a child of the worker (killed)
    slow = work.root / "slow.yaml"
    # 250 kB (below the 256 KiB bound) with a syntax error at its end: libyaml finds it at once,
    # then PyYAML's loader, whose message is reported, takes about a second to reach it
    slow.write_text("x:\n" + "  - [1, 2]\n" * 23_000 + "]\n")
    fuzzing._invoke_inprocess(["validate", fuzzing.TASK_FILE], work.root, 30.0)  # imports paid before the short limit
    assert fuzzing._invoke_inprocess(["validate", "slow.yaml"], work.root, 0.05).timed_out
    assert fuzz_cache.zygote().run(["validate", "slow.yaml"], work.root, 0.05).timed_out


if __name__ == "__main__":
    sys.exit(fuzzing.main(sys.argv[1:]))
