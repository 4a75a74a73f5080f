"""Seeded fuzzing of the ``dmpctl`` command line: the cases, a sandbox, a runner and the verdicts.

Used by ``tests/test_fuzz.py`` (pytest, CI) and runnable alone (``python tests/test_fuzz.py``).

Every case runs one ``dmpctl`` command in a fresh sandbox folder ``BASE/work`` (the command's
working directory): a copy of the shipped task file (possibly mutated), its recordings and
primitives when the case needs them, and a few *user files* that no command may touch
(``notes.txt``, ``docs/``). Around the command the whole of ``BASE`` is snapshotted
(path -> size, mtime_ns, sha1; links and special files by kind) and compared afterwards:
anything that changed outside what the command is allowed to write fails the case. Allowed:
``validate`` nothing; ``learn`` the task's ``primitives/``; ``run`` its ``runs/`` and
``primitives/`` (run learns stale primitives again, README) and an ``--out`` folder only where
the case names a new one (or a previous run's); ``record`` ``recordings/``; ``import`` the ``-o``
file; ``plot`` the task's ``figures/`` or the ``-o`` file the case names.

Verdicts (:func:`classify`):

- ``clean``: exit 2 and stderr a short message starting with ``error:`` (one line per problem;
  the option parser's own usage errors count too); for ``run`` also exit 1 (the task ran and
  failed). No exception escaped (only ``SystemExit``), no ``Traceback`` in the output.
- ``accepted``: exit 0, no traceback.
- ``traceback``: another exception escaped, or ``Traceback`` was printed.
- ``hang``: the case exceeded its time limit.
- ``crash``: a subprocess died of a signal (segfault, out of memory).
- ``unclean``: any other exit (exit 1 of a command that is not ``run``, exit 2 without an
  ``error:`` message, a message far too long).

Cases run in-process with typer's CliRunner under a SIGALRM time limit (imports paid once),
except those that may block or allocate without bound inside C code (a FIFO, ``/dev/zero``,
alias bombs, huge declared durations and shapes, Rerun connections): each of those runs in a
process of its own, forked from a worker that imported dmpctl once (:class:`Zygote`), with an
address-space limit and a time limit, killed with its process group when the time is up.

Cases are seeded (:data:`SEED`, ``DMPCTL_FUZZ_SEED`` picks another): random choices are made by
a seeded hash of what they change (a key path, a line's content, a corruption's name, see
:func:`_rank`), so a case keeps its id and content when the shipped task file or the list of
corruptions is edited elsewhere; the hand-written task-file cases edit the frozen
``tests/data/validation_task.yaml``. Sandboxes hard-link the shipped data from one copy made per
session (dmpctl replaces files by renaming; a write through a link is detected and reported).
"""

from __future__ import annotations

import contextlib
import copy
import fnmatch
import hashlib
import io
import json
import math
import os
import random
import re
import shlex
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO_ROOT = Path(__file__).resolve().parents[1]
SHIPPED_TASK = REPO_ROOT / "tasks" / "cut_eggplant.yaml"
VALIDATION_TASK = REPO_ROOT / "tests" / "data" / "validation_task.yaml"
TASK_NAME = "cut_eggplant"
#: The sandbox is laid out as the project: the task file, its data folder (primitives, runs,
#: figures) beside it, the demonstrations where the task file's ``recordings:`` key says
#: (relative to it; absent: ``DATA_DIR/recordings``). Paths relative to the sandbox's root, the
#: commands' working directory.
TASK_FILE = "tasks/cut_eggplant.yaml"
DATA_DIR = "tasks/cut_eggplant"


def _recordings_dir() -> str:
    key = yaml.safe_load(SHIPPED_TASK.read_text(encoding="utf-8")).get("recordings")
    if not isinstance(key, str):
        return f"{DATA_DIR}/recordings"
    return os.path.normpath(os.path.join(os.path.dirname(TASK_FILE), key)).replace(os.sep, "/")


REC_DIR = _recordings_dir()
SHIPPED_RECORDINGS = REPO_ROOT / REC_DIR
SHIPPED_PRIMITIVES = REPO_ROOT / DATA_DIR / "primitives"

SEED = int(os.environ.get("DMPCTL_FUZZ_SEED", "20240611"))

#: Per-case time limits (s). A correct product answers a refused case in well under a second;
#: a ``run`` that is accepted simulates the task (about 4 s at --speed 5).
TIMEOUT_VALIDATE = 10.0
TIMEOUT_DATA = 30.0
TIMEOUT_RUN = 60.0
TIMEOUT_SUBPROCESS = 20.0
#: Address-space limit of the subprocess cases (a reader that expands /dev/zero or a zip bomb
#: stops with a MemoryError there instead of eating the shared machine's memory).
SUBPROCESS_MEMORY = 3 * 2**30
#: ``run`` cases add ``--speed 5`` unless they are about the speed: a product that does not
#: refuse a bad output path up front then costs ~4 s instead of ~10 s before the check.
FAST = ("--speed", "5")

#: A clean error message: at most this many lines, each at most this long.
MAX_ERROR_LINES = 40
MAX_ERROR_LINE = 1000

GROUPS = ("task-files", "data-files", "options")
FAILING = ("traceback", "hang", "crash", "unclean")

def _shipped_steps() -> tuple[tuple[tuple[str, str], ...], dict[tuple[str, str], int]]:
    """(arm, step) of the shipped task in order, and each step's repeats (its recordings and
    primitives are named after them); a step repeated until a check holds counts once (it runs
    at least once: the files the cases corrupt must exist in every run)."""
    data = yaml.safe_load(SHIPPED_TASK.read_text(encoding="utf-8"))
    steps = tuple((arm, step["name"]) for arm in ("left", "right") for step in data["arms"][arm])
    repeats = {(arm, step["name"]): (1 if isinstance(step.get("repeat", 1), dict) else int(step.get("repeat", 1)))
               for arm in ("left", "right") for step in data["arms"][arm]}
    return steps, repeats


STEPS, REPEATS = _shipped_steps()


# ============================================================================================
# The sandbox


@dataclass
class Work:
    """The sandbox of one case: ``base`` is snapshotted, ``root`` (= ``base/work``) is the
    command's working directory and holds the task file."""

    base: Path

    @property
    def root(self) -> Path:
        return self.base / "work"

    @property
    def task(self) -> Path:
        return self.root / TASK_FILE

    @property
    def taskdir(self) -> Path:
        """The folder holding the task file (paths in the task file are relative to it)."""
        return self.task.parent

    @property
    def data(self) -> Path:
        return self.root / DATA_DIR

    @property
    def recordings(self) -> Path:
        return self.root / REC_DIR

    @property
    def primitives(self) -> Path:
        return self.data / "primitives"

    @property
    def run(self) -> Path:
        return self.data / "runs" / "latest"


USER_FILES = {
    "notes.txt": "my notes: do not touch\n",
    "docs/index.md": "# my documents\n",
    "docs/img/keep.txt": "keep me\n",
}


class Cache:
    """Session-wide material: a pristine copy of the shipped data (the repository's tasks/ is
    only ever read, once) and, made on first use, one reference run to corrupt."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self._pristine: Path | None = None
        self._run: Path | None = None
        self.run_note = ""
        self._zygote: Zygote | None = None

    def zygote(self) -> Zygote:
        if self._zygote is None:
            self._zygote = Zygote(self.directory.parent / (self.directory.name + "-worker"))
        return self._zygote

    def close(self) -> None:
        if self._zygote is not None:
            self._zygote.close()

    def pristine(self) -> Path:
        """The shared copy that sandboxes hard-link to (cheap to set up and to hash)."""
        if self._pristine is None:
            target = self.directory / "pristine"
            if not target.exists():
                for sub, source in (("recordings", SHIPPED_RECORDINGS), ("primitives", SHIPPED_PRIMITIVES)):
                    if not source.is_dir():
                        raise RuntimeError(f"{source}: the shipped task's {sub} are missing (the data-file cases corrupt copies of them)")
                    shutil.copytree(source, target / sub)
            self._pristine = target
            self._pristine_state = self._state(target)
        return self._pristine

    @staticmethod
    def _state(folder: Path) -> dict[str, tuple]:
        return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(folder.rglob("*")) if p.is_file()}

    def shared_changed(self) -> list[str]:
        """Files of the shared copies that a case changed through a hard link (then made again)."""
        changed = []
        for folder, state in ((self._pristine, getattr(self, "_pristine_state", None)), (self._run, getattr(self, "_run_state", None))):
            if folder is None or state is None:
                continue
            now = self._state(folder) if folder.is_dir() else {}
            if now != state:
                changed += [f"modified the shared copy {path} (through a hard link)" for path in sorted(set(state) | set(now))
                            if state.get(path) != now.get(path)]
        if changed:
            shutil.rmtree(self.directory, ignore_errors=True)
            self.directory.mkdir(parents=True)
            self._pristine = self._run = None
        return changed

    def reference_run(self) -> Path:
        """``runs/latest`` of one real run at --speed 5 (made once); if ``dmpctl run`` is broken,
        a stand-in made of the demonstrations and a minimal run.json (said in :attr:`run_note`)."""
        if self._run is not None:
            return self._run
        work = make_work(self.directory / "reference", data=True, cache=self)
        verdict, detail = classify("run", _invoke_inprocess(["run", TASK_FILE, *FAST], work.root, 120.0))
        folder = work.run
        if not (folder / "run.json").is_file():
            self.run_note = f"the reference run failed ({verdict}: {detail}); corrupting a stand-in run folder"
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            executions = []
            for arm, step in STEPS:
                repeats = REPEATS[(arm, step)]
                for k in range(1, repeats + 1):
                    name = f"{arm}-{step}" + ("" if k == 1 else f"-{k}") + ".npz"
                    shutil.copy2(work.recordings / f"{arm}-{step}.npz", folder / name)
                    executions.append({"arm": arm, "step": step, "repeat": k, "repeats": repeats, "path": name})
            (folder / "run.json").write_text(json.dumps({"format": "dmpctl-run", "version": 1, "executions": executions}))
        self._run = folder
        self._run_state = self._state(folder)
        return folder


def make_work(base: Path, task_text: bytes | None = None, data: bool = False, with_run: bool = False,
              cache: Cache | None = None) -> Work:
    work = Work(Path(base))
    work.root.mkdir(parents=True, exist_ok=True)
    work.task.parent.mkdir(parents=True, exist_ok=True)
    work.task.write_bytes(SHIPPED_TASK.read_bytes() if task_text is None else task_text)
    for name, text in USER_FILES.items():
        path = work.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    if data or with_run:
        assert cache is not None
        source = cache.pristine()
        _link_tree(source / "recordings", work.recordings)
        _link_tree(source / "primitives", work.primitives)
    else:
        work.recordings.mkdir(parents=True, exist_ok=True)  # where the task file says (empty)
    if with_run:
        assert cache is not None
        _link_tree(cache.reference_run(), work.run)
    return work


def _link_tree(source: Path, target: Path) -> None:
    """A copy of ``source`` made of hard links (dmpctl replaces files by renaming: a link is
    never written through; :meth:`Cache.shared_changed` checks that)."""
    shutil.copytree(source, target, copy_function=os.link)


def unshare(path: Path) -> None:
    """Make ``path`` a file of its own before editing it in place (it may be a hard link)."""
    if path.is_file() and not path.is_symlink() and path.stat().st_nlink > 1:
        data = path.read_bytes()
        info = path.stat()
        path.unlink()
        path.write_bytes(data)
        os.utime(path, ns=(info.st_atime_ns, info.st_mtime_ns))


# ============================================================================================
# Snapshots


_SHA1: dict[tuple, str] = {}


def _sha1(path: str, info: os.stat_result) -> str:
    key = (info.st_dev, info.st_ino, info.st_size, info.st_mtime_ns)  # hard-linked copies hash once
    if key not in _SHA1:
        digest = hashlib.sha1()
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
        _SHA1[key] = digest.hexdigest()
    return _SHA1[key]


def snapshot(base: Path) -> dict[str, tuple]:
    """path (relative to ``base``) -> what it is: files by size, mtime and content; links by
    target (never followed); special files (FIFOs) by kind only (never opened)."""
    entries: dict[str, tuple] = {}
    if not os.path.lexists(base):
        return entries
    for directory, dirs, files in os.walk(base):
        for name in dirs + files:
            path = os.path.join(directory, name)
            rel = os.path.relpath(path, base)
            try:
                info = os.lstat(path)
            except OSError:
                continue
            if stat.S_ISLNK(info.st_mode):
                entries[rel] = ("link", os.readlink(path))
            elif stat.S_ISDIR(info.st_mode):
                entries[rel] = ("dir",)
            elif stat.S_ISREG(info.st_mode):
                entries[rel] = ("file", info.st_size, info.st_mtime_ns, _sha1(path, info))
            else:
                entries[rel] = ("special", stat.S_IFMT(info.st_mode))
    return entries


def changes(before: dict[str, tuple], after: dict[str, tuple]) -> list[tuple[str, str]]:
    """(path, added/removed/modified), sorted."""
    found = []
    for path in sorted(set(before) | set(after)):
        if path not in after:
            found.append((path, "removed"))
        elif path not in before:
            found.append((path, "added"))
        elif before[path] != after[path] and before[path][0] != "dir":
            found.append((path, "modified"))
    return found


def _allowed(path: str, kind: str, prefixes: list[str], added_dir: bool) -> bool:
    """Whether a change at ``path`` (relative to the sandbox's base) is one the command may make:
    at or below an allowed path, or matching an allowed glob pattern (``outside/*.png``)."""
    for prefix in prefixes:
        if any(c in prefix for c in "*?[") and fnmatch.fnmatchcase(path, prefix):
            return True
        if path == prefix or path.startswith(prefix + "/"):
            return True
        if added_dir and prefix.startswith(path + "/"):  # a folder made on the way to an allowed one
            return True
    return False


# ============================================================================================
# Cases and outcomes


@dataclass
class Case:
    """One command in one sandbox.

    ``argv`` may hold the tokens ``{root}`` (the sandbox's absolute path) and ``{deep}`` (enough
    ``../`` to reach ``/``); paths in it are relative to the sandbox (the working directory).
    ``allowed`` lists the paths, relative to the sandbox's root (``../x``: to its base), that the
    command may write, or glob patterns of them."""

    id: str
    group: str
    argv: tuple[str, ...]
    allowed: tuple[str, ...] = ()
    task_text: bytes | None = None
    data: bool = False
    with_run: bool = False
    setup: Callable[[Work, random.Random], None] | None = None
    isolate: bool = False
    timeout: float | None = None
    #: simulates a whole task (a run that is accepted, or a case that needs the reference run)
    slow: bool = False

    @property
    def command(self) -> str:
        return self.argv[0]

    def shown(self) -> str:
        parts = []
        for arg in self.argv:
            if len(arg) > 80:
                arg = arg[:60] + f"...({len(arg)} chars)"
            parts.append(arg)
        return "dmpctl " + shlex.join(parts).replace("\x00", "\\0")

    def limit(self) -> float:
        if self.timeout is not None:
            return self.timeout
        if self.command in ("run", "record"):
            return TIMEOUT_RUN
        if self.isolate:
            return TIMEOUT_SUBPROCESS
        return TIMEOUT_VALIDATE if self.command == "validate" else TIMEOUT_DATA

    def __repr__(self) -> str:  # pytest shows it in failures
        return f"Case({self.id}: {self.shown()})"


@dataclass
class Invocation:
    """What one command did: its exit code (None: killed), output, the exception that escaped
    (in-process: ``SystemExit`` for a clean exit), whether its time ran out, the signal that
    ended it (a subprocess)."""

    exit_code: int | None
    stdout: str
    stderr: str
    exception: BaseException | None = None
    exc_info: Any = None
    timed_out: bool = False
    signal: int | None = None


@dataclass
class Outcome:
    case: Case
    verdict: str
    exit_code: int | None
    seconds: float
    detail: str = ""
    changed: list[str] = field(default_factory=list)
    stdout: str = ""
    stderr: str = ""

    @property
    def ok(self) -> bool:
        return self.verdict not in FAILING and not self.changed

    def explain(self) -> str:
        lines = [f"{self.case.id}: {self.verdict} (exit {self.exit_code}, {self.seconds:.1f} s): {self.case.shown()}"]
        if self.detail:
            lines.append(f"  {self.detail}")
        if self.changed:
            lines.append("  changed outside what the command may write: " + "; ".join(self.changed[:8])
                         + (f"; ... {len(self.changed) - 8} more" if len(self.changed) > 8 else ""))
        if not self.ok and self.stderr.strip():
            head = re.sub(r"(.)\1{19,}", lambda m: m.group(1) * 3 + f"...({len(m.group(0))}x)", self.stderr.strip())[:300]
            lines.append("  stderr (start): " + head.replace("\n", "\n  | "))
        if not self.ok:
            tail = re.sub(r"(.)\1{19,}", lambda m: m.group(1) * 3 + f"...({len(m.group(0))}x)", self.stderr.strip() or self.stdout.strip())[-1500:]
            if tail:
                lines.append("  output (end): " + tail.replace("\n", "\n  | "))
        return "\n".join(lines)

    def as_property(self) -> dict:
        """What the table needs, as plain data (a pytest report's user property, which crosses
        from an xdist worker to the controlling process)."""
        return {"id": self.case.id, "group": self.case.group, "argv": list(self.case.argv), "verdict": self.verdict,
                "exit_code": self.exit_code, "seconds": self.seconds, "detail": self.detail, "changed": list(self.changed)}

    @classmethod
    def from_property(cls, data: dict) -> Outcome:
        case = Case(id=data["id"], group=data["group"], argv=tuple(data["argv"]))
        return cls(case, data["verdict"], data["exit_code"], data["seconds"], data["detail"], list(data["changed"]))


def _SHOW_WARNING(message, category, filename, lineno, file=None, line=None):
    """Python's way of showing a warning, on the (captured) stderr; pytest replaces
    ``warnings.showwarning`` while a test runs."""
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


class CaseTimeout(BaseException):
    """Raised by SIGALRM inside a case (a BaseException: no ``except Exception`` swallows it)."""


def _on_alarm(signum, frame):
    raise CaseTimeout()


def _innermost(tb_entries) -> str:
    ours = [entry for entry in tb_entries if f"{os.sep}dmpctl{os.sep}" in entry.filename and "site-packages" not in entry.filename]
    entry = (ours or tb_entries or [None])[-1]
    if entry is None:
        return ""
    filename = entry.filename
    if str(REPO_ROOT) in filename:
        filename = os.path.relpath(filename, REPO_ROOT)
    return f" [at {filename}:{entry.lineno} in {entry.name}]"


def _app():
    from dmpctl.cli import app

    return app


_COMMAND: list = []


def _command():
    if not _COMMAND:
        import typer.main

        _COMMAND.append(typer.main.get_command(_app()))
    return _COMMAND[0]


def _invoke_inprocess(argv: list[str], cwd: Path, limit: float) -> Invocation:
    from unittest import mock

    from typer.testing import CliRunner

    here = os.getcwd()
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    result = None
    timed_out = False
    try:
        try:
            os.chdir(cwd)
            with warnings.catch_warnings():
                # as in a process of its own: warnings shown once, on stderr (not pytest's record)
                warnings.simplefilter("default")
                warnings.showwarning = _SHOW_WARNING
                signal.setitimer(signal.ITIMER_REAL, limit)
                # typer builds the click command from the app at each invoke (12 ms): once is enough
                with mock.patch("typer.testing._get_command", lambda app: _command()):
                    result = CliRunner().invoke(_app(), argv, prog_name="dmpctl")
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    except CaseTimeout:
        timed_out = True
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        os.chdir(here)
    if timed_out or result is None:
        return Invocation(None, "", "", timed_out=True)
    return Invocation(result.exit_code, result.stdout, result.stderr, result.exception, result.exc_info)


_BOOT = (
    "import resource, sys\n"
    "limit = int(sys.argv.pop(1))\n"
    "resource.setrlimit(resource.RLIMIT_AS, (limit, limit))\n"
    "from dmpctl.cli import app\n"
    "app(prog_name='dmpctl')\n"
)


def _invoke_subprocess(argv: list[str], cwd: Path, limit: float) -> Invocation:
    env = dict(os.environ, PYTHONFAULTHANDLER="1", COLUMNS="100")
    if not env.get("DISPLAY"):
        env.setdefault("MUJOCO_GL", "egl")
    process = subprocess.Popen([sys.executable, "-c", _BOOT, str(SUBPROCESS_MEMORY), *argv], cwd=cwd, env=env,
                               stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               start_new_session=True)
    try:
        out, err = process.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)  # the group of the process started here, only
        out, err = process.communicate()
        return Invocation(None, out.decode("utf-8", "replace"), err.decode("utf-8", "replace"), timed_out=True)
    code = process.returncode
    return Invocation(code, out.decode("utf-8", "replace"), err.decode("utf-8", "replace"),
                      signal=-code if code < 0 else None)


# A worker that has imported dmpctl and its heavy libraries once and forks one child per isolated
# case: the child is a process of its own (own address-space limit, own session, killed with its
# group when its time is up) that starts in milliseconds instead of a second.
_ZYGOTE = r"""
import io, json, os, resource, signal, sys, time, traceback
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from dmpctl.cli import app
for name in ("dmpctl.task.loading", "dmpctl.task.learning", "dmpctl.task.recording", "dmpctl.task.importing",
             "dmpctl.task.execution", "dmpctl.task.teaching", "dmpctl.viz.figures", "dmpctl.viz.hooks",
             "matplotlib.figure", "matplotlib.backends.backend_agg", "mujoco"):
    try:
        __import__(name)
    except Exception:
        pass
page = os.sysconf("SC_PAGE_SIZE")
with open("/proc/self/statm") as f:
    base = int(f.read().split()[0]) * page
channel = os.fdopen(os.dup(1), "w")
channel.write(json.dumps({"ready": True, "vsz": base}) + "\n"); channel.flush()
for line in sys.stdin:
    request = json.loads(line)
    sys.stdout.flush(); sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        try:
            os.setsid()
            limit = base + request["memory"]
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            for fd, name in ((1, "stdout"), (2, "stderr")):
                target = os.open(request[name], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                os.dup2(target, fd); os.close(target)
            null = os.open(os.devnull, os.O_RDONLY); os.dup2(null, 0); os.close(null)
            os.chdir(request["cwd"])
            sys.argv = ["dmpctl", *request["argv"]]
            code = 0
            try:
                app(args=request["argv"], prog_name="dmpctl")
            except SystemExit as error:
                code = error.code if isinstance(error.code, int) else (0 if error.code is None else 1)
            except BaseException:
                traceback.print_exc()
                code = 1
            sys.stdout.flush(); sys.stderr.flush()
            os._exit(code)
        except BaseException:
            traceback.print_exc()
            sys.stderr.flush()
            os._exit(120)
    deadline = time.monotonic() + request["limit"]
    timed_out, status = False, 0
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            _, status = os.waitpid(pid, 0)
            timed_out = True
            break
        time.sleep(0.005)
    signum = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
    code = os.WEXITSTATUS(status) if os.WIFEXITED(status) else None
    channel.write(json.dumps({"code": code, "signal": signum, "timed_out": timed_out}) + "\n"); channel.flush()
"""


class Zygote:
    """The pre-imported worker (started on first use, one per session)."""

    def __init__(self, scratch: Path) -> None:
        self.scratch = Path(scratch)
        self.scratch.mkdir(parents=True, exist_ok=True)
        self.process: subprocess.Popen | None = None
        self.broken = False

    def _start(self) -> bool:
        env = dict(os.environ, PYTHONFAULTHANDLER="1", COLUMNS="100")
        if not env.get("DISPLAY"):
            env.setdefault("MUJOCO_GL", "egl")
        with open(self.scratch / "zygote.log", "ab") as log:
            self.process = subprocess.Popen([sys.executable, "-c", _ZYGOTE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                            stderr=log, cwd=self.scratch, env=env, text=True, start_new_session=True)
        reply = self._read(120.0)
        if not reply or not reply.get("ready"):
            self.close()
            self.broken = True
            return False
        return True

    def _read(self, timeout: float) -> dict | None:
        import select

        assert self.process is not None and self.process.stdout is not None
        ready, _, _ = select.select([self.process.stdout], [], [], timeout)
        if not ready:
            return None
        line = self.process.stdout.readline()
        return json.loads(line) if line else None

    def run(self, argv: list[str], cwd: Path, limit: float) -> Invocation | None:
        """The child's invocation, or None when the worker is unusable (then use a subprocess)."""
        if self.broken or (self.process is None and not self._start()):
            return None
        out, err = self.scratch / "child.out", self.scratch / "child.err"
        request = {"argv": argv, "cwd": str(cwd), "limit": limit, "memory": SUBPROCESS_MEMORY, "stdout": str(out), "stderr": str(err)}
        try:
            assert self.process is not None and self.process.stdin is not None
            self.process.stdin.write(json.dumps(request) + "\n")
            self.process.stdin.flush()
            reply = self._read(limit + 30.0)
        except (OSError, ValueError):
            reply = None
        if reply is None:  # the worker itself is stuck or gone: start another next time
            self.close()
            return Invocation(None, "", "", timed_out=True)
        text = [path.read_text("utf-8", "replace") if path.exists() else "" for path in (out, err)]
        return Invocation(reply["code"], text[0], text[1], timed_out=reply["timed_out"], signal=reply["signal"])

    def close(self) -> None:
        if self.process is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)  # the worker's own group (children have their own)
            self.process.wait()
            self.process = None


def _resolve(argv: tuple[str, ...], work: Work) -> list[str]:
    deep = "../" * (len(work.root.resolve().parts) + 2)
    return [arg.replace("{root}", str(work.root)).replace("{deep}", deep) for arg in argv]


def classify(command: str, run: Invocation) -> tuple[str, str]:
    """(verdict, detail) of one invocation (see the module's docstring)."""
    if run.timed_out:
        return "hang", "exceeded its time limit"
    text = run.stdout + run.stderr
    if run.signal is not None:
        return "crash", f"killed by signal {run.signal} ({signal.Signals(run.signal).name})"
    if run.exception is not None and not isinstance(run.exception, SystemExit):
        entries = traceback.extract_tb(run.exc_info[2]) if run.exc_info else []
        message = str(run.exception).splitlines()[0][:300] if str(run.exception) else ""
        return "traceback", f"{type(run.exception).__name__}: {message}{_innermost(entries)}"
    if "Traceback (most recent call last)" in text or "Fatal Python error" in text:
        lines = run.stderr.strip().splitlines() or text.strip().splitlines()
        last = next((line for line in reversed(lines) if line and not line.startswith(" ")), lines[-1] if lines else "")
        frames = re.findall(r'File "([^"]+)", line (\d+), in (\S+)', text)
        ours = [f for f in frames if f"{os.sep}dmpctl{os.sep}" in f[0] and "site-packages" not in f[0]]
        where = ""
        if ours or frames:
            filename, line, name = (ours or frames)[-1]
            filename = os.path.relpath(filename, REPO_ROOT) if str(REPO_ROOT) in filename else filename
            where = f" [at {filename}:{line} in {name}]"
        if "Fatal Python error" in text:
            last = next(line for line in text.splitlines() if "Fatal Python error" in line)
        return "traceback", f"{last.strip()[:300]}{where}"
    code = run.exit_code
    if code == 0:
        return "accepted", ""
    if code == 1 and command == "run":
        return "clean", "the task ran and failed (exit 1)"
    stderr = run.stderr.strip()
    if code == 2:
        usage = stderr.startswith("Usage:") and "Error" in stderr
        lines = stderr.splitlines()
        if stderr.startswith("error:") or usage:
            # runs of one character (a 5000-character name the user gave) count as a few
            longest = max(len(re.sub(r"(.)\1{19,}", r"\1\1\1", line)) for line in lines)
            if len(lines) > MAX_ERROR_LINES or longest > MAX_ERROR_LINE:
                return "unclean", f"error message too long ({len(lines)} lines, longest {longest} chars)"
            if usage:
                return "clean", "usage error: " + " ".join(re.sub(r"[\u2500-\u257f]+", " ", " ".join(lines[2:])).split())[:300]
            return "clean", lines[0][:300]
        first = lines[0][:200] if lines else "(empty stderr)"
        return "unclean", f"exit 2 without an 'error:' message: {first}"
    first = stderr.splitlines()[0][:200] if stderr else "(empty stderr)"
    return "unclean", f"exit {code}: {first}"


def run_case(case: Case, base: Path, cache: Cache, keep: bool = False) -> Outcome:
    """Build the sandbox, run the command, compare the snapshots, classify."""
    base = Path(base)
    base.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    try:
        work = make_work(base, task_text=case.task_text, data=case.data, with_run=case.with_run, cache=cache)
        if case.setup is not None:
            case.setup(work, random.Random(f"{SEED}:{case.id}:setup"))
        argv = _resolve(case.argv, work)
        before = snapshot(base)
        if case.isolate:
            run = cache.zygote().run(argv, work.root, case.limit()) or _invoke_subprocess(argv, work.root, case.limit())
        else:
            run = _invoke_inprocess(argv, work.root, case.limit())
        seconds = time.perf_counter() - started
        after = snapshot(base)
        verdict, detail = classify(case.command, run)
        allowed = [path[3:] if path.startswith("../") else f"work/{path}" for path in case.allowed]
        changed = [f"{what} {path}" for path, what in changes(before, after)
                   if not _allowed(path, what, allowed, what == "added" and after.get(path, ("",))[0] == "dir")]
        changed += cache.shared_changed()
        return Outcome(case, verdict, run.exit_code, seconds, detail, changed, run.stdout, run.stderr)
    finally:
        if not keep:
            _remove(base)


def _remove(base: Path) -> None:
    def onerror(function, path, excinfo):
        try:
            os.chmod(path, 0o700)
            function(path)
        except OSError:
            pass

    shutil.rmtree(base, onerror=onerror)


# ============================================================================================
# Helpers for generating cases


def _slug(text: str, most: int = 48) -> str:
    text = re.sub(r"[^A-Za-z0-9_.\[\]=+-]+", "_", str(text))
    return text[:most] or "x"


def _loc(path: tuple) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(top)"


def _walk(node: Any, path: tuple = ()) -> list[tuple[tuple, Any]]:
    found = []
    if isinstance(node, dict):
        for key, value in node.items():
            found.append((path + (key,), value))
            found += _walk(value, path + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            found.append((path + (i,), value))
            found += _walk(value, path + (i,))
    return found


def _get(node: Any, path: tuple) -> Any:
    for part in path:
        node = node[part]
    return node


def _set(data: Any, path: tuple, value: Any) -> Any:
    data = copy.deepcopy(data)
    parent = _get(data, path[:-1])
    parent[path[-1]] = value
    return data


def _delete(data: Any, path: tuple) -> Any:
    data = copy.deepcopy(data)
    parent = _get(data, path[:-1])
    del parent[path[-1]]
    return data


def _rename(data: Any, path: tuple, new: str) -> Any:
    data = copy.deepcopy(data)
    parent = _get(data, path[:-1])
    items = [(new if key == path[-1] else key, value) for key, value in parent.items()]
    parent.clear()
    parent.update(items)
    return data


def _dump(data: Any) -> bytes:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=4096).encode("utf-8")


def _typo(key: str, rng: random.Random, taken: set[str]) -> str:
    for _ in range(20):
        i = rng.randrange(len(key))
        kind = rng.choice(("swap", "drop", "double", "upper", "plural", "dash"))
        if kind == "swap" and len(key) > 1:
            i = min(i, len(key) - 2)
            new = key[:i] + key[i + 1] + key[i] + key[i + 2:]
        elif kind == "drop" and len(key) > 1:
            new = key[:i] + key[i + 1:]
        elif kind == "double":
            new = key[:i] + key[i] + key[i:]
        elif kind == "upper":
            new = key[:1].upper() + key[1:]
        elif kind == "plural":
            new = key + "s"
        else:
            new = key.replace("_", "-") if "_" in key else key + "_"
        if new != key and new not in taken:
            return new
    return key + "_x"


NASTY = [
    ("true", True), ("false", False), ("text", "text"), ("empty-text", ""), ("empty-list", []),
    ("list", [1, 2, 3]), ("empty-map", {}), ("map", {"a": 1}), ("null", None), ("1e308", 1e308),
    ("int-400-digits", 10**400), ("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf), ("-1", -1),
    ("-1e9", -1e9), ("zero", 0), ("2^63", 2**63), ("on", "on"), ("unicode", "ñ€😀\u202e"),
    ("10k-chars", "x" * 10000), ("nested-list", [[[]]]), ("list-of-null", [None]), ("half", 0.5),
    ("-0.0", -0.0), ("tiny", 1e-320),
]

NAN, INF = math.nan, math.inf

def _quat(q: list) -> Callable[[dict], dict]:
    """A waypoint with ``quat: q`` instead of its ``rpy_deg``."""
    return lambda waypoint: {**{k: v for k, v in waypoint.items() if k != "rpy_deg"}, "quat": q}


#: Targeted values at known keys of the frozen validation task (path, value or a function of
#: the value there, label).
SEMANTIC = [
    (("arms", "right", 1, "repeat"), 0, "0"), (("arms", "right", 1, "repeat"), 21, "21"),
    (("arms", "right", 1, "repeat"), 10**9, "1e9"), (("arms", "right", 1, "repeat"), 2.5, "2.5"),
    (("arms", "right", 1, "repeat"), True, "true"),
    (("defaults", "dmp", "n_basis"), 2, "2"), (("defaults", "dmp", "n_basis"), 301, "301"),
    (("defaults", "dmp", "n_basis"), 10**12, "1e12"), (("defaults", "dmp", "orientation"), "quaternion", "quaternion"),
    (("defaults", "speed"), 0, "0"), (("defaults", "speed"), 1e308, "1e308"), (("defaults", "speed"), NAN, "nan"),
    (("defaults", "speed"), 1e-300, "1e-300"),
    (("arms", "left", 0, "teach", "waypoints", 0, "duration"), 1e308, "1e308"),
    (("arms", "left", 0, "teach", "waypoints", 0, "duration"), 0, "0"),
    (("arms", "left", 0, "teach", "waypoints", 0, "duration"), -5, "-5"),
    (("arms", "left", 0, "teach", "waypoints", 0, "duration"), NAN, "nan"),
    (("arms", "left", 0, "teach", "waypoints", 0, "duration"), INF, "inf"),
    (("arms", "left", 0, "teach", "waypoints", 0, "dwell"), -1e308, "-1e308"),
    (("arms", "left", 0, "teach", "waypoints", 0, "rpy_deg"), [1e308, 0, 0], "1e308"),
    (("arms", "left", 0, "teach", "waypoints", 0, "rpy_deg"), [NAN, 0, 0], "nan"),
    (("arms", "left", 0, "teach", "waypoints", 0, "rpy_deg"), [0, 0], "two"),
    (("arms", "left", 0, "teach", "waypoints", 0, "rpy_deg"), [0, 0, 0, 0], "four"),
    (("arms", "left", 0, "teach", "waypoints", 0, "position"), [1e308, 0, 0], "1e308"),
    (("arms", "left", 0, "teach", "waypoints", 0, "position"), [0.5, 0.2, -5.0], "below-table"),
    (("arms", "left", 0, "teach", "waypoints", 0, "position"), ["a", "b", "c"], "text"),
    (("arms", "left", 0, "teach", "waypoints", 0, "hand"), "nope", "unknown-shape"),
    (("arms", "left", 0, "teach", "waypoints", 0, "frame"), "nope", "unknown-frame"),
    (("arms", "left", 0, "teach", "waypoints", 0, "quat"), [1, 0, 0, 0], "quat-and-rpy"),
    (("arms", "left", 3, "teach", "waypoints", 0), _quat([1, 0, 0, 0]), "quat-identity"),
    (("arms", "left", 3, "teach", "waypoints", 0), _quat([0, 0, 0, 0]), "quat-zero"),
    (("arms", "left", 3, "teach", "waypoints", 0), _quat([NAN, 0, 0, 0]), "quat-nan"),
    (("arms", "left", 3, "teach", "waypoints", 0), _quat([1e308, 1e308, 0, 0]), "quat-1e308"),
    (("arms", "left", 3, "teach", "waypoints", 0), _quat([1e-320, 0, 0, 0]), "quat-denormal"),
    (("arms", "left", 3, "teach", "waypoints", 0), _quat([1, 0, 0]), "quat-three"),
    (("arms", "left", 3, "teach", "waypoints", 0), _quat([2, 0, 0, 0]), "quat-not-unit"),
    (("arms", "left", 0, "teach", "waypoints"), [], "empty"),
    (("arms", "left", 0, "teach"), None, "null"),
    (("arms", "left", 1, "goal", "offset", "position"), [0.2, 0, 0], "too-far"),
    (("arms", "left", 1, "goal", "offset", "position"), [NAN, 0, 0], "nan"),
    (("arms", "left", 1, "goal", "offset", "position"), [-1e308, 0, 0], "-1e308"),
    (("arms", "left", 1, "goal", "offset", "fingers"), {"thumb": 0.6}, "too-much"),
    (("arms", "left", 1, "goal", "offset", "fingers"), {"toe": 0.1}, "toe"),
    (("arms", "left", 1, "goal", "offset", "fingers"), {"right_index_j1": 0.1}, "other-side"),
    (("arms", "left", 1, "goal", "offset", "fingers"), {"thumb": [0.1, 0.2]}, "two-values"),
    (("arms", "left", 1, "goal", "offset", "fingers"), {"index_j3": 0.1}, "coupled-j3"),
    (("arms", "left", 1, "goal", "offset", "fingers"), {"thumb": NAN}, "nan"),
    (("arms", "left", 0, "goal", "frame"), "nope", "unknown"), (("arms", "left", 0, "goal", "frame"), "knife", "knife"),
    (("arms", "left", 0, "goal", "frame"), "", "empty"), (("arms", "left", 0, "goal", "path"), "nope", "nope"),
    (("arms", "left", 0, "goal", "rotate_with_frame"), "maybe", "maybe"),
    (("arms", "left", 0, "speed"), 0, "0"), (("arms", "left", 0, "speed"), -1, "-1"),
    (("arms", "left", 0, "duration"), 1e-9, "1e-9"), (("arms", "left", 0, "duration"), 1e9, "1e9"),
    (("arms", "left", 0, "dmp"), {"n_basis": 3, "orientation": "components", "forcing_scaling": "goal_distance"}, "all"),
    (("arms", "left", 1, "name"), "grasp_eggplant", "duplicate"), (("arms", "left", 1, "name"), "Place On Board", "spaces"),
    (("arms", "left", 1, "name"), "../../etc", "traversal"), (("arms", "left", 1, "name"), "a" * 300, "300-chars"),
    (("arms", "left", 2, "wait_for"), ["final"], "final"), (("arms", "left", 2, "wait_for"), ["cut", "cut"], "twice"),
    (("arms", "left", 2, "wait_for"), ["release"], "own-step"), (("arms", "left", 2, "wait_for"), "cut", "text"),
    (("arms", "right", 0, "wait_for"), ["release"], "deadlock"),
    (("arms", "left", 0, "wait_for"), ["final"], "deadlock-2"),
    (("arms", "left"), [], "empty"), (("arms", "right"), [], "empty"), (("arms",), {"left": [], "right": []}, "both-empty"),
    (("arms", "up"), [], "third-arm"),
    (("scene", "workspace"), {"x": [0.8, 0.3], "y": [-0.35, 0.35]}, "reversed"),
    (("scene", "workspace"), {"x": [NAN, 1.0], "y": [-0.35, 0.35]}, "nan"),
    (("scene", "workspace"), {"x": [-1e308, 1e308], "y": [-1e308, 1e308]}, "huge"),
    (("scene", "objects", "eggplant", "randomize"), {"x": [0.0, 5.0], "y": [0.18, 0.33], "yaw_deg": [-45, 5]}, "outside"),
    (("scene", "objects", "eggplant", "randomize"), {"x": [0.5, 0.6], "y": [0.2, 0.3], "yaw_deg": [1e308, -1e308]}, "yaw-huge"),
    (("scene", "objects", "eggplant", "body"), "nope", "unknown-body"), (("scene", "objects", "eggplant", "body"), "", "empty"),
    (("scene", "objects", "eggplant", "body"), "world", "world"),
    (("scene", "objects"), {}, "none"), (("scene", "table_height"), NAN, "nan"), (("scene", "table_height"), 1e308, "1e308"),
    (("scene", "table_height"), -1, "-1"),
    (("initial_posture", "right", "holding"), "eggplant", "eggplant"), (("initial_posture", "right", "holding"), "nope", "nope"),
    (("initial_posture", "left", "holding"), "knife", "knife-twice"), (("initial_posture", "keyframe"), "nope", "nope"),
    (("initial_posture", "left", "joints"), {"a1": 1e308}, "1e308"), (("initial_posture", "left", "joints"), {"a9": 0}, "a9"),
    (("initial_posture", "left", "joints"), {"a1": NAN}, "nan"),
    (("hand_shapes", "wrap"), {}, "empty"), (("hand_shapes", "wrap"), {"thumb": [1, 2, 3, 4]}, "four"),
    (("hand_shapes", "wrap"), {"thumb": 99}, "99"), (("hand_shapes", "open"), {"thumb": 1}, "redefine-open"),
    (("name",), "Cut Eggplant", "spaces"), (("name",), "../../etc", "traversal"), (("name",), "a" * 300, "300-chars"),
    (("name",), "", "empty"), (("name",), "con", "con"),
    (("version",), 2, "2"), (("version",), "1", "text"), (("version",), 1.0, "1.0"),
    (("teacher", "seed"), -1, "-1"), (("teacher", "seed"), 2**64, "2^64"), (("teacher", "tremor"), 1e308, "1e308"),
    (("teacher", "timing_jitter"), NAN, "nan"),
]

TOP_LEVEL = [
    ("empty", b""), ("null", b"~\n"), ("empty-list", b"[]\n"), ("list", b"- a\n- b\n"), ("number", b"42\n"),
    ("two-docs", b"version: 1\n---\nversion: 1\n"), ("comment-only", b"# nothing here\n"), ("doc-end", b"...\n"),
    ("directive-only", b"%YAML 1.1\n---\n"), ("bad-directive", b"%YAML 9.9\n---\nversion: 1\n"),
    ("tag-directive", b"%TAG ! tag:evil.example,2024:\n---\nversion: !x 1\n"), ("bom-utf16", "version: 1\n".encode("utf-16")),
    ("only-nul", b"\x00" * 64), ("question-key", b"? [a, b]\n: 1\n"), ("bool-keys", b"on: 1\noff: 2\nyes: 3\n"),
    ("int-keys", b"1: a\n2.5: b\nnull: c\n"),
]


def _text_line_indices(lines: list[bytes], pattern: bytes) -> list[int]:
    return [i for i, line in enumerate(lines) if re.match(pattern, line)]


# ============================================================================================
# Group 1: task files (dmpctl validate)


def _scene_line(text: bytes, value: str) -> bytes:
    """The task text with ``scene.model`` set (its commented-out line replaced)."""
    lines = text.split(b"\n")
    for i, line in enumerate(lines):
        if line.lstrip().startswith(b"# model:"):
            lines[i] = b"  model: " + value.encode("utf-8")
            return b"\n".join(lines)
    raise AssertionError("no '# model:' line in the base task file")


def _write(path: Path, data: bytes | str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        data = data.encode("utf-8")
    path.write_bytes(data)


def _scene_targets() -> list[tuple[str, str, Callable[[Work, random.Random], None] | None, bool]]:
    """(label, YAML value of scene.model, setup, isolate); relative paths are relative to the
    task file's folder (the sandbox's ``tasks/``), whose parent holds the user's files."""
    png = REPO_ROOT / "docs" / "fig6.png"
    darias = REPO_ROOT / "robots" / "darias"

    def copy_png(work, rng):
        shutil.copy(png, work.taskdir / "fig.png")

    def empty(work, rng):
        _write(work.taskdir / "empty.xml", b"")

    def include(name, target, extra=None):
        def setup(work, rng):
            _write(work.taskdir / name, f'<mujoco model="x"><include file="{target}"/><worldbody/></mujoco>\n')
            if extra:
                extra(work)
        return setup

    def fifo(work, rng):
        os.mkfifo(work.taskdir / "scene.fifo")

    def loop(work, rng):
        os.symlink("loop.xml", work.taskdir / "loop.xml")

    def not_mjcf(work, rng):
        _write(work.taskdir / "notmjcf.xml", "<html><body>not a MuJoCo model</body></html>\n")

    def huge_xml(work, rng):  # a valid-looking MJCF of 80 MiB: above any sane scene bound
        with open(work.taskdir / "huge.xml", "wb") as handle:
            handle.write(b'<mujoco model="x"><!--')
            handle.write(b"x" * (80 * 2**20))
            handle.write(b"--><worldbody/></mujoco>\n")

    return [
        ("etc-passwd", '"/etc/passwd"', None, False),
        ("png", '"fig.png"', copy_png, False),
        ("empty-file", '"empty.xml"', empty, False),
        ("the-yaml-itself", f'"{os.path.basename(TASK_FILE)}"', None, False),
        ("directory", '"../docs"', None, False),
        ("empty-string", '""', None, False),
        ("dot", '"."', None, False),
        ("nul-byte", '"bad\\0name.xml"', None, False),
        ("darias-robot-only", json.dumps(str(darias / "darias.xml")), None, False),
        ("darias-scene", json.dumps(str(darias / "scene.xml")), None, False),
        ("darias-objects", json.dumps(str(darias / "objects.xml")), None, False),
        ("not-mjcf-xml", '"notmjcf.xml"', not_mjcf, False),
        ("includes-notes-txt", '"inc_notes.xml"', include("inc_notes.xml", "../notes.txt"), False),
        ("includes-missing", '"inc_missing.xml"', include("inc_missing.xml", "nowhere.xml"), False),
        ("includes-directory", '"inc_dir.xml"', include("inc_dir.xml", "../docs"), False),
        ("nonexistent", '"nowhere.xml"', None, False),
        ("traversal-etc-passwd", json.dumps("../" * 40 + "etc/passwd"), None, False),
        ("name-too-long", json.dumps("x" * 5000 + ".xml"), None, False),
        ("number", "123", None, False),
        ("list", "[a.xml, b.xml]", None, False),
        ("symlink-loop", '"loop.xml"', loop, False),
        ("fifo", '"scene.fifo"', fifo, True),
        ("dev-zero", '"/dev/zero"', None, True),
        ("proc-self-mem", '"/proc/self/mem"', None, True),
        ("includes-itself", '"inc_self.xml"', include("inc_self.xml", "inc_self.xml"), True),
        ("includes-dev-zero", '"inc_zero.xml"', include("inc_zero.xml", "/dev/zero"), True),
        ("includes-fifo", '"inc_fifo.xml"', include("inc_fifo.xml", "scene.fifo", lambda w: os.mkfifo(w.taskdir / "scene.fifo")), True),
        ("huge-mjcf", '"huge.xml"', huge_xml, True),
    ]


def _with_recordings_key(text: bytes, value: str) -> bytes | None:
    """The shipped task's text with its ``recordings:`` key set to ``value`` (None: it has none)."""
    lines = text.split(b"\n")
    for i, line in enumerate(lines):
        if line.startswith(b"recordings:"):
            lines[i] = b"recordings: " + value.encode("utf-8")
            return b"\n".join(lines)
    return None


def _recordings_targets() -> list[tuple[str, str, Callable[[Work, random.Random], None] | None, bool, bool]]:
    """(label, YAML value of the task's ``recordings:`` key, setup, isolate, also at learn)."""
    def fifo(work, rng):
        os.mkfifo(work.root / "rec.fifo")

    def loop(work, rng):
        os.symlink("loop_dir", work.root / "loop_dir")

    return [
        ("etc", '"/etc"', None, False, True),
        ("empty-string", '""', None, False, False),
        ("dot-the-task-folder", '"."', None, False, True),
        ("user-file", '"../notes.txt"', None, False, True),
        ("user-folder", '"../docs"', None, False, True),
        ("missing-folder", '"../recordings/nope"', None, False, False),
        ("the-data-folder", f'"{os.path.basename(DATA_DIR)}"', None, False, False),
        ("the-primitives-folder", f'"{os.path.basename(DATA_DIR)}/primitives"', None, False, True),
        ("traversal-etc", json.dumps("../" * 40 + "etc"), None, False, False),
        ("nul-byte", '"rec\0ordings"', None, False, False),
        ("name-too-long", json.dumps("r" * 5000), None, False, False),
        ("number", "123", None, False, False),
        ("list", "[a, b]", None, False, False),
        ("null", "null", None, False, False),
        ("symlink-loop", '"../loop_dir"', loop, False, True),
        ("fifo", '"../rec.fifo"', fifo, True, True),
        ("dev-zero", '"/dev/zero"', None, True, True),
    ]


def _lols(levels: int, width: int = 10) -> str:
    lines = [f"x-lol0: &l0 [{', '.join(['lol'] * width)}]"]
    for k in range(1, levels + 1):
        lines.append(f"x-lol{k}: &l{k} [{', '.join([f'*l{k - 1}'] * width)}]")
    return "\n".join(lines) + "\n"


class _Frozen(bytes):
    """The frozen validation task's text: a ``replace`` that finds nothing is a mistake here."""

    def replace(self, old: bytes, new: bytes, count: int = -1) -> _Frozen:  # type: ignore[override]
        assert old in self, f"{old!r} is not in tests/data/validation_task.yaml"
        return _Frozen(bytes.replace(self, old, new, count))


def _rank(*parts: object) -> int:
    """A seeded, stable number for a choice: choosing the items of smallest rank keeps a case's
    choice (and its id) when the file is edited elsewhere."""
    return int(hashlib.sha1(":".join(map(str, (SEED, *parts))).encode()).hexdigest()[:12], 16)


def _choose(items: list, count: int, *family: object, key: Callable[[Any], object] = str) -> list:
    return sorted(items, key=lambda item: _rank(*family, key(item)))[:count]


def _line_keys(lines: list[bytes]) -> list[tuple[bytes, int]]:
    """Each line as (content, how many equal lines came before it): stable under edits elsewhere."""
    seen: Counter = Counter()
    keys = []
    for line in lines:
        keys.append((line, seen[line]))
        seen[line] += 1
    return keys


def _line_tag(key: tuple[bytes, int]) -> str:
    """``name-abcd[-k]``: the line's key, a short hash of its content, its repetition."""
    line, again = key
    name = line.split(b":")[0].strip(b" -{").decode("utf-8", "replace") or "line"
    return f"{_slug(name, 24)}-{hashlib.sha1(line.strip()).hexdigest()[:4]}" + (f"-{again + 1}" if again else "")


def task_file_cases() -> list[Case]:
    """The mutations of both task files. The random families choose by :func:`_rank` of what
    they change (a key path, a line's content, a fraction of the file), so that editing the
    shipped task keeps the other cases and their ids; the hand-written cases edit the frozen
    tests/data/validation_task.yaml ("val")."""
    cases: list[Case] = []
    bases = {"egg": SHIPPED_TASK.read_bytes(), "val": VALIDATION_TASK.read_bytes()}

    def add(name: str, text: bytes | None, argv: tuple[str, ...] = ("validate", TASK_FILE), **kw) -> None:
        cases.append(Case(id=f"task-{name}", group="task-files", argv=argv, task_text=text, **kw))

    add("egg-control-shipped", bases["egg"])
    add("val-control-validation-task", bases["val"])

    for base, text in bases.items():
        big = base == "egg"
        data = yaml.safe_load(text)
        nodes = _walk(data)
        keyed = [(p, v) for p, v in nodes if isinstance(p[-1], str)]
        loc = lambda item: _loc(item[0])  # noqa: E731

        for path, _ in _choose(nodes, 8 if big else 4, base, "delete", key=loc):
            add(f"{base}-delete-{_slug(_loc(path), 60)}", _dump(_delete(data, path)))

        for path, _ in _choose(keyed, 6 if big else 3, base, "rename", key=loc):
            siblings = set(_get(data, path[:-1]))
            new = _typo(path[-1], random.Random(f"{SEED}:{base}:rename:{_loc(path)}"), siblings)
            add(f"{base}-rename-{_slug(_loc(path), 60)}-to-{_slug(new, 20)}", _dump(_rename(data, path, new)))

        for path, _ in _choose(nodes, 16 if big else 6, base, "replace", key=loc):
            label, value = NASTY[_rank(base, "replace-value", _loc(path)) % len(NASTY)]
            add(f"{base}-replace-{_slug(_loc(path), 60)}={label}", _dump(_set(data, path, value)))

        lines = text.split(b"\n")
        keys = _line_keys(lines)
        for i in _choose(_text_line_indices(lines, rb"^\s*[A-Za-z_]+:"), 3 if big else 1, base, "duplicate", key=lambda i: keys[i]):
            add(f"{base}-duplicate-key-{_line_tag(keys[i])}", b"\n".join(lines[: i + 1] + [lines[i]] + lines[i + 1:]))
        flow = [i for i, line in enumerate(lines) if re.search(rb"\{\s*[A-Za-z_]+:", line)]
        for i in _choose(flow, 3 if big else 1, base, "duplicate-flow", key=lambda i: keys[i]):
            line = lines[i]
            j = line.index(b"{") + 1
            first = line[j:].split(b":")[0].strip()
            add(f"{base}-duplicate-flow-key-{_line_tag(keys[i])}", b"\n".join(lines[:i] + [line[:j] + first + b": 0, " + line[j:]] + lines[i + 1:]))

        rng = random.Random(f"{SEED}:{base}:truncate")
        for fraction in sorted({round(rng.uniform(0.0005, 0.9995), 4) for _ in range(5 if big else 3)}):
            add(f"{base}-truncate-at-{fraction * 100:.2f}pct", text[: max(1, int(fraction * len(text)))])
        first_multibyte = next((i for i, b in enumerate(text) if b >= 0x80), None)
        if first_multibyte is not None:
            add(f"{base}-truncate-inside-utf8-char", text[: first_multibyte + 1])

        rng = random.Random(f"{SEED}:{base}:bytes")
        for _ in range(4 if big else 2):
            fraction, junk = round(rng.random(), 4), rng.randbytes(rng.randint(1, 64))
            at = int(fraction * len(text))
            add(f"{base}-random-bytes-{len(junk)}-at-{fraction * 100:.2f}pct", text[:at] + junk + text[at:])
        for _ in range(1):
            fraction, junk = round(rng.random(), 4), rng.randbytes(16)
            at = min(int(fraction * len(text)), len(text) - 16)
            add(f"{base}-overwrite-16-bytes-at-{fraction * 100:.2f}pct", text[:at] + junk + text[at + 16:])

        modes = ("indent", "after-colon", "mixed")
        for i in _choose(_text_line_indices(lines, rb"^  +\S+.*: "), 3 if big else 1, base, "tabs", key=lambda i: keys[i]):
            stripped = lines[i].lstrip(b" ")
            depth = len(lines[i]) - len(stripped)
            mode = modes[_rank(base, "tab-mode", keys[i]) % len(modes)]
            if mode == "indent":
                new = b"\t" * max(1, depth // 2) + stripped
            elif mode == "mixed":
                new = b" " * (depth - 1) + b"\t" + stripped
            else:
                new = lines[i].replace(b": ", b":\t", 1)
            add(f"{base}-tab-{mode}-{_line_tag(keys[i])}", b"\n".join(lines[:i] + [new] + lines[i + 1:]))

    # Hand-written cases: on the frozen validation task (its text never changes).
    egg = _Frozen(bases["val"])
    egg_lines = egg.split(b"\n")
    description = next(i for i, line in enumerate(egg_lines) if line.startswith(b"description:"))

    def with_description(value: bytes) -> bytes:
        return b"\n".join(egg_lines[:description] + [b"description: " + value] + egg_lines[description + 1:])

    # encodings and odd characters
    add("val-latin1-e-acute", egg.replace(b"description: Grasp", b"description: Gr\xe9sp", 1))
    add("val-0xff-byte", egg.replace(b"name: cut_eggplant", b"name: cut_\xffeggplant", 1))
    add("val-lone-surrogate", egg.replace(b"description: Grasp", b"description: \xed\xa0\x80Grasp", 1))
    add("val-utf8-bom", b"\xef\xbb\xbf" + egg)
    add("val-utf16-whole-file", egg.decode("utf-8").encode("utf-16"))
    add("val-nul-bytes", egg.replace(b"description: Grasp", b"description: \x00\x00Grasp", 1))
    add("val-control-chars", egg.replace(b"description: Grasp", b"description: \x07\x1b[31mGrasp\x08", 1))
    add("val-crlf", egg.replace(b"\n", b"\r\n"))
    add("val-cr-only", egg.replace(b"\n", b"\r"))
    add("val-nel-line-separators", egg.replace(b"\n", "\u2028".encode(), 40))

    # deep nesting
    for n in (3000, 5000, 20000):
        add(f"val-deep-brackets-{n}", with_description(b"[" * n + b"]" * n))
        add(f"val-deep-flow-maps-{n}", with_description(b"{a: " * n + b"1" + b"}" * n))
    add("val-deep-brackets-3000-at-arms-left", egg.replace(b"arms:\n  left:\n", b"arms:\n  left: " + b"[" * 3000 + b"]" * 3000 + b"\n  left_:\n", 1))
    add("val-deep-block-maps-1000", egg + b"\nnest:\n" + b"".join(b"  " * i + b"a:\n" for i in range(1, 1000)) + b"  " * 1000 + b"1\n")
    add("val-deep-block-seqs-5000", egg + b"\nnest: " + b"- " * 5000 + b"1\n")
    add("val-deep-unclosed-brackets-20000", with_description(b"[" * 20000))

    # aliases and anchors
    lols = _lols(4).encode()
    add("val-alias-bomb-1e5-unused", egg + b"\n" + lols)
    add("val-alias-bomb-1e5-wait-for", lols + egg.replace(b"wait_for: [cut]", b"wait_for: *l4", 1))
    add("val-alias-bomb-1e5-hand-shape", lols + egg.replace(b"  preshape:   {", b"  bomb: {thumb: *l4}\n  preshape:   {", 1))
    add("val-alias-bomb-1e5-description", lols + with_description(b"*l4"))
    add("val-alias-bomb-1e5-offset", lols + egg.replace(b"position: [0.0, 0.0, -0.01]", b"position: *l4", 1))
    big = _lols(9).encode()
    add("val-alias-bomb-1e9-wait-for", big + egg.replace(b"wait_for: [cut]", b"wait_for: *l9", 1), isolate=True)
    add("val-alias-bomb-1e9-hand-shapes", big + egg.replace(b"  preshape:   {", b"  bomb: *l9\n  preshape:   {", 1), isolate=True)
    add("val-alias-bomb-1e9-workspace", big + egg.replace(b"workspace: {x: [0.30, 0.80]", b"workspace: {x: *l9", 1), isolate=True)
    add("val-alias-recursive-list", egg.replace(b"wait_for: [cut]", b"wait_for: &r [*r]", 1))
    add("val-alias-recursive-map", egg.replace(b"teacher: {seed: 7,", b"teacher: &t {t: *t, seed: 7,", 1))
    add("val-alias-recursive-merge", egg.replace(b"teacher: {seed: 7,", b"teacher: &t {<<: *t, seed: 7,", 1))
    add("val-alias-undefined", egg.replace(b"wait_for: [cut]", b"wait_for: *nothing", 1))
    add("val-alias-merge-non-mapping", egg.replace(b"teacher: {seed: 7,", b"teacher: {<<: 5, seed: 7,", 1))
    add("val-alias-merge-list-of-scalars", egg.replace(b"teacher: {seed: 7,", b"teacher: {<<: [1, 2], seed: 7,", 1))
    add("val-alias-as-key", b"k: &k tremor\n" + egg.replace(b"teacher: {seed: 7,", b"teacher: {*k : 1, seed: 7,", 1))
    add("val-alias-reused-step", egg.replace(b"  right:\n", b"  right:\n    - &s {name: extra, goal: {frame: world}}\n", 1)
        .replace(b"      wait_for: [cut]", b"      wait_for: [cut]\n      x: *s", 1))

    # tags and implicit types
    add("val-tag-python-object", with_description(b'!!python/object/apply:os.system ["touch pwned.txt"]'))
    add("val-tag-python-name", with_description(b"!!python/name:os.system"))
    add("val-tag-binary-bad", with_description(b"!!binary not-base64!"))
    add("val-tag-set", with_description(b"!!set {a, b}"))
    add("val-tag-custom", with_description(b"!custom 1"))
    add("val-tag-float-text", egg.replace(b"table_height: 0.75", b"table_height: !!float abc", 1))
    add("val-tag-int-text", egg.replace(b"n_basis: 30", b"n_basis: !!int abc", 1))
    add("val-tag-timestamp-invalid", egg.replace(b"name: cut_eggplant", b"name: !!timestamp 2024-13-45", 1))
    add("val-implicit-timestamp-invalid", with_description(b"2024-13-45"))
    add("val-implicit-timestamp-name", egg.replace(b"name: cut_eggplant", b"name: 2024-02-30", 1))
    add("val-int-5000-digits", egg.replace(b"n_basis: 30", b"n_basis: 1" + b"0" * 5000, 1))
    add("val-int-5000-digits-in-list", egg.replace(b"workspace: {x: [0.30, 0.80]", b"workspace: {x: [0.30, 1" + b"0" * 5000 + b"]", 1))
    add("val-float-1e999999", egg.replace(b"table_height: 0.75", b"table_height: 1e999999", 1))
    add("val-float-neg-inf", egg.replace(b"table_height: 0.75", b"table_height: -.inf", 1))
    add("val-float-nan", egg.replace(b"table_height: 0.75", b"table_height: .nan", 1))
    add("val-int-hex-octal-sexagesimal", egg.replace(b"n_basis: 30", b"n_basis: 0x1e", 1).replace(b"seed: 7", b"seed: 1:30", 1))
    add("val-float-huge-digits", egg.replace(b"table_height: 0.75", b"table_height: 0." + b"7" * 100000, 1))

    # whole-file shapes
    for label, text in TOP_LEVEL:
        add(f"top-level-{label}", text)
    add("val-huge-comment-5MiB", egg + b"\n#" + b"x" * (5 * 2**20) + b"\n")
    add("val-huge-scalar-3MiB", with_description(b'"' + b"y" * (3 * 2**20) + b'"'))
    add("val-20k-keys", egg + b"\n" + b"".join(b"k%d: 1\n" % i for i in range(20_000)))

    # scene.model pointing at odd targets
    for label, value, setup, isolate in _scene_targets():
        add(f"val-scene-model-{label}", _scene_line(egg, value), setup=setup, isolate=isolate)

    # the shipped task's recordings: key pointing at odd targets
    for label, value, setup, isolate, _ in _recordings_targets():
        text = _with_recordings_key(bases["egg"], value)
        if text is not None:
            add(f"egg-recordings-key-{label}", text, setup=setup, isolate=isolate)

    # semantic mutations at known keys
    data = yaml.safe_load(egg)
    chosen = {id(m) for m in _choose(SEMANTIC, 90, "semantic", key=lambda m: (_loc(m[0]), m[2]))}
    for path, value, label in (m for m in SEMANTIC if id(m) in chosen):
        try:
            if callable(value):  # a transformation of the value there
                value = value(_get(data, path))
            mutated = _set(data, path, value)
        except (KeyError, IndexError, TypeError) as error:
            raise AssertionError(f"semantic mutation at a missing key of tests/data/validation_task.yaml: {_loc(path)}") from error
        add(f"val-semantic-{_slug(_loc(path), 60)}={label}", _dump(mutated))
    both = _set(_set(data, ("arms", "left", 0, "speed"), 1.0), ("arms", "left", 0, "duration"), 5.0)
    add("val-semantic-speed-and-duration", _dump(both))

    # the task file itself is not a regular file
    def fifo(work, rng):
        os.mkfifo(work.root / "task.fifo")

    def loop(work, rng):
        os.symlink("loop.yaml", work.root / "loop.yaml")

    def dangling(work, rng):
        os.symlink("nowhere.yaml", work.root / "dangling.yaml")

    def to_zero(work, rng):
        os.symlink("/dev/zero", work.root / "zero.yaml")

    add("path-fifo", None, ("validate", "task.fifo"), setup=fifo, isolate=True)
    add("path-dev-zero", None, ("validate", "/dev/zero"), isolate=True)
    add("path-symlink-to-dev-zero", None, ("validate", "zero.yaml"), setup=to_zero, isolate=True)
    add("path-proc-self-mem", None, ("validate", "/proc/self/mem"), isolate=True)
    add("path-directory", None, ("validate", "docs"))
    add("path-empty-string", None, ("validate", ""))
    add("path-nonexistent", None, ("validate", "nowhere.yaml"))
    add("path-nul-byte", None, ("validate", "bad\x00.yaml"))
    add("path-name-too-long", None, ("validate", "x" * 5000 + ".yaml"))
    add("path-symlink-loop", None, ("validate", "loop.yaml"), setup=loop)
    add("path-dangling-symlink", None, ("validate", "dangling.yaml"), setup=dangling)
    add("path-below-a-file", None, ("validate", "notes.txt/task.yaml"))
    add("path-good-and-bad", None, ("validate", TASK_FILE, "nowhere.yaml", "docs"))
    return cases


# ============================================================================================
# Group 2: data files (recordings, primitives, runs) for learn, plot and run


def _members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def _save_members(path: Path, members: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=True, **members)
    path.write_bytes(buffer.getvalue())


def _header(members: dict[str, np.ndarray]) -> dict[str, Any]:
    return json.loads(str(members["header"][()]))


def _edit_header(edit: Callable[[dict[str, Any], random.Random], Any]) -> Callable[[Path, random.Random], None]:
    def apply(path: Path, rng: random.Random) -> None:
        members = _members(path)
        header = _header(members)
        result = edit(header, rng)
        text = result if isinstance(result, str) else json.dumps(header)
        members["header"] = np.array(text)
        _save_members(path, members)
    return apply


def _edit_member(edit: Callable[[str, np.ndarray, random.Random], Any], pick: Callable[[dict], list[str]] | None = None):
    def apply(path: Path, rng: random.Random) -> None:
        members = _members(path)
        names = (pick or _float_members)(members)
        name = rng.choice(sorted(names))
        new = edit(name, members[name], rng)
        if new is None:
            del members[name]
        else:
            members[name] = new
        _save_members(path, members)
    return apply


def _float_members(members: dict) -> list[str]:
    return [n for n, a in members.items() if n != "header" and a.dtype.kind == "f" and a.size > 0]


def _array_members(members: dict) -> list[str]:
    return [n for n in members if n != "header"]


def _two_d(members: dict) -> list[str]:
    return [n for n, a in members.items() if n != "header" and a.ndim >= 2] or _float_members(members)


def _set_element(value: float):
    def edit(name, array, rng):
        array = array.copy()
        flat = array.reshape(-1)
        flat[rng.randrange(flat.size)] = min(value, float(np.finfo(array.dtype).max)) if array.dtype.kind == "f" else value
        return array
    return edit


def _bytes_edit(edit: Callable[[bytes, random.Random], bytes]) -> Callable[[Path, random.Random], None]:
    def apply(path: Path, rng: random.Random) -> None:
        path.write_bytes(edit(path.read_bytes(), rng))
    return apply


def _flip(where: str, count: tuple[int, int] = (1, 16)):
    def edit(data: bytes, rng: random.Random) -> bytes:
        data = bytearray(data)
        lo, hi = {"any": (0, len(data)), "head": (0, 64), "tail": (max(0, len(data) - 400), len(data))}[where]
        for _ in range(rng.randint(*count)):
            data[rng.randrange(lo, hi)] ^= 1 << rng.randrange(8)
        return bytes(data)
    return edit


def _replace_with(kind: str) -> Callable[[Path, random.Random], None]:
    def apply(path: Path, rng: random.Random) -> None:
        path.unlink()
        if kind == "directory":
            path.mkdir()
            (path / "header.npy").write_bytes(b"")
        elif kind == "fifo":
            os.mkfifo(path)
        elif kind == "dev-zero":
            os.symlink("/dev/zero", path)
        elif kind == "symlink-loop":
            os.symlink(path.name, path)
        elif kind == "dangling-symlink":
            os.symlink("nowhere.npz", path)
        elif kind == "symlink-etc-passwd":
            os.symlink("/etc/passwd", path)
        else:
            raise AssertionError(kind)
    return apply


def _zip_with(extra: dict[str, bytes], keep: bool = True) -> Callable[[Path, random.Random], None]:
    def apply(path: Path, rng: random.Random) -> None:
        old = path.read_bytes()
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as archive:
            if keep:
                with zipfile.ZipFile(io.BytesIO(old)) as source:
                    for info in source.infolist():
                        archive.writestr(info, source.read(info))
            for name, data in extra.items():
                archive.writestr(name, data)
        path.write_bytes(buffer.getvalue())
    return apply


def _huge_declared_member(path: Path, rng: random.Random) -> None:
    """A member whose .npy header declares 2**31 float64 (16 GiB) and holds 64 bytes."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (2**31,)})
    members = _members(path)
    name = rng.choice(sorted(_float_members(members)))
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for other, array in members.items():
            if other != name:
                member = io.BytesIO()
                np.lib.format.write_array(member, array, allow_pickle=False)
                archive.writestr(f"{other}.npy", member.getvalue())
        archive.writestr(f"{name}.npy", header.getvalue() + b"\x00" * 64)
    path.write_bytes(buffer.getvalue())


def _deflate_bomb(path: Path, rng: random.Random) -> None:
    """A known member (``state_end`` of a recording, the position weights of primitives)
    replaced by 1 GiB of zeros with a matching .npy header, deflated to about 1 MiB."""
    members = _members(path)
    name = "state_end" if "state_end" in members else "primitive.position.weights"
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for other, array in members.items():
            if other != name:
                member = io.BytesIO()
                np.lib.format.write_array(member, array, allow_pickle=False)
                archive.writestr(f"{other}.npy", member.getvalue())
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (2**27,)})
        with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
            member.write(header.getvalue())
            block = b"\x00" * 2**24
            for _ in range(64):
                member.write(block)
    path.write_bytes(buffer.getvalue())


def _other_file(path: Path, rng: random.Random) -> None:
    others = sorted(p for p in path.parent.glob("*.npz") if p != path)
    shutil.copy(rng.choice(others), path)


def _deep_json(depth: int) -> str:
    return "[" * depth + "]" * depth


def _common_kinds() -> list[tuple[str, Callable[[Path, random.Random], None], bool]]:
    """(name, corrupt(path, rng), isolate) for any dmpctl .npz."""
    return [
        ("truncate-random", _bytes_edit(lambda d, r: d[: r.randrange(1, len(d))]), False),
        ("truncate-half", _bytes_edit(lambda d, r: d[: len(d) // 2]), False),
        ("truncate-tail", _bytes_edit(lambda d, r: d[: len(d) - r.randint(1, 64)]), False),
        ("truncate-to-magic", _bytes_edit(lambda d, r: d[:4]), False),
        ("flip-bits", _bytes_edit(_flip("any")), False),
        ("flip-bits-head", _bytes_edit(_flip("head", (1, 4))), False),
        ("flip-bits-central-directory", _bytes_edit(_flip("tail", (1, 4))), False),
        ("zero-block", _bytes_edit(lambda d, r: (lambda at: d[:at] + b"\x00" * 4096 + d[at + 4096:])(r.randrange(max(1, len(d) - 4096)))), False),
        ("random-bytes", _bytes_edit(lambda d, r: r.randbytes(r.randint(1, 4096))), False),
        ("random-after-magic", _bytes_edit(lambda d, r: b"PK\x03\x04" + r.randbytes(2048)), False),
        ("empty-file", _bytes_edit(lambda d, r: b""), False),
        ("text-file", _bytes_edit(lambda d, r: b"hello, I am not an archive\n"), False),
        ("empty-zip", _zip_with({}, keep=False), False),
        ("zip-of-a-text-file", _zip_with({"notes.txt": b"hello"}, keep=False), False),
        ("zip-extra-member-npy", _zip_with({"extra.npy": (lambda b: (np.save(b, np.arange(3.0)), b.getvalue())[1])(io.BytesIO())}), False),
        ("zip-extra-member-text", _zip_with({"README.txt": b"surprise"}), False),
        ("zip-extra-member-traversal", _zip_with({"../../evil.npy": b"x"}), False),
        ("directory", _replace_with("directory"), False),
        ("symlink-loop", _replace_with("symlink-loop"), False),
        ("dangling-symlink", _replace_with("dangling-symlink"), False),
        ("symlink-etc-passwd", _replace_with("symlink-etc-passwd"), False),
        ("another-steps-file", _other_file, False),
        ("member-missing", _edit_member(lambda n, a, r: None, _array_members), False),
        ("member-drop-column", _edit_member(lambda n, a, r: a[..., :-1] if a.ndim >= 2 else a[:-1], _two_d), False),
        ("member-flattened", _edit_member(lambda n, a, r: a.reshape(-1), _two_d), False),
        ("member-0d", _edit_member(lambda n, a, r: np.array(1.0)), False),
        ("member-few-rows", _edit_member(lambda n, a, r: a[:3]), False),
        ("member-no-rows", _edit_member(lambda n, a, r: a[:0]), False),
        ("member-transposed", _edit_member(lambda n, a, r: np.ascontiguousarray(a.T), _two_d), False),
        ("member-int8", _edit_member(lambda n, a, r: a.astype(np.int8)), False),
        ("member-complex", _edit_member(lambda n, a, r: a.astype(np.complex128)), False),
        ("member-text", _edit_member(lambda n, a, r: a.astype(str)), False),
        ("member-bool", _edit_member(lambda n, a, r: a.astype(bool)), False),
        ("member-float16", _edit_member(lambda n, a, r: a.astype(np.float16)), False),
        ("member-pickled-object", _edit_member(lambda n, a, r: np.array([{"evil": 1}, None], dtype=object)), False),
        ("member-structured", _edit_member(lambda n, a, r: np.zeros(a.shape[:1], dtype=[("x", "<f8"), ("y", "<i4")])), False),
        ("member-datetime", _edit_member(lambda n, a, r: np.zeros(a.shape, dtype="datetime64[s]")), False),
        ("nan-element", _edit_member(_set_element(math.nan)), False),
        ("inf-element", _edit_member(_set_element(math.inf)), False),
        ("huge-element", _edit_member(_set_element(1e300)), False),
        ("header-missing", _edit_member(lambda n, a, r: None, lambda m: ["header"]), False),
        ("header-not-json", _edit_header(lambda h, r: "{not json"), False),
        ("header-json-list", _edit_header(lambda h, r: "[1, 2, 3]"), False),
        ("header-json-string", _edit_header(lambda h, r: '"a string"'), False),
        ("header-json-deep", _edit_header(lambda h, r: _deep_json(100_000)), False),
        ("header-json-nan-everywhere", _edit_header(lambda h, r: json.dumps({k: math.nan for k in h})), False),
        ("header-huge-5MiB", _edit_header(lambda h, r: h.__setitem__("extra", "z" * (5 * 2**20))), False),
        ("header-member-2d-text", _edit_member(lambda n, a, r: np.array([[str(a[()])]]), lambda m: ["header"]), False),
        ("header-member-bytes", _edit_member(lambda n, a, r: np.frombuffer(str(a[()]).encode(), dtype=np.uint8), lambda m: ["header"]), False),
        ("header-drop-field", _edit_header(lambda h, r: h.pop(r.choice(sorted(h)))), False),
        ("header-field-wrong-type", _edit_header(lambda h, r: h.__setitem__(r.choice(sorted(h)), r.choice([None, [], {}, "x", 5, True, -1.5]))), False),
        ("header-version-3", _edit_header(lambda h, r: h.__setitem__("version", 3)), False),
        ("header-version-0", _edit_header(lambda h, r: h.__setitem__("version", 0)), False),
        ("header-version-text", _edit_header(lambda h, r: h.__setitem__("version", str(h["version"]))), False),
        ("header-version-true", _edit_header(lambda h, r: h.__setitem__("version", True)), False),
        ("header-version-float", _edit_header(lambda h, r: h.__setitem__("version", float(h["version"]) + 0.5)), False),
        ("header-version-huge", _edit_header(lambda h, r: h.__setitem__("version", 10**30)), False),
        ("header-version-null", _edit_header(lambda h, r: h.__setitem__("version", None)), False),
        ("header-format-other", _edit_header(lambda h, r: h.__setitem__("format", "dmpctl-recording" if h["format"] != "dmpctl-recording" else "dmpctl-learned-step")), False),
        ("header-format-null", _edit_header(lambda h, r: h.__setitem__("format", None)), False),
        ("header-task-other", _edit_header(lambda h, r: h.__setitem__("task", "other_task")), False),
        ("header-arm-other", _edit_header(lambda h, r: h.__setitem__("arm", {"left": "right", "right": "left"}.get(h.get("arm"), "left"))), False),
        ("header-arm-bogus", _edit_header(lambda h, r: h.__setitem__("arm", ["left"])), False),
        ("header-step-other", _edit_header(lambda h, r: h.__setitem__("step", "../../etc/passwd")), False),
        ("fifo", _replace_with("fifo"), True),
        ("symlink-dev-zero", _replace_with("dev-zero"), True),
        ("member-declares-16GiB", _huge_declared_member, True),
        ("zip-bomb-member-1GiB", _deflate_bomb, True),
    ]


def _recording_kinds() -> list[tuple[str, Callable[[Path, random.Random], None], bool]]:
    def scale_time(factor: float):
        def edit(path: Path, rng: random.Random) -> None:
            members = _members(path)
            header = _header(members)
            members["t"] = members["t"] * factor
            header["rate_hz"] = header["rate_hz"] / factor
            members["header"] = np.array(json.dumps(header))
            _save_members(path, members)
        return edit

    def t_edit(edit):
        def apply(path: Path, rng: random.Random) -> None:
            members = _members(path)
            members["t"] = edit(members["t"].copy(), rng)
            _save_members(path, members)
        return apply

    def quat_zero(path: Path, rng: random.Random) -> None:
        members = _members(path)
        q = members["tcp_quat"].copy()
        q[rng.randrange(len(q))] = 0
        members["tcp_quat"] = q
        _save_members(path, members)

    def unknown_nan(path: Path, rng: random.Random) -> None:
        members = _members(path)
        header = _header(members)
        name = rng.choice(["tcp_pos", "tcp_quat", "hand_q", "t"])
        header["unknown"] = [name]
        members[name] = np.full_like(members[name], np.nan)
        members["header"] = np.array(json.dumps(header))
        _save_members(path, members)

    def object_names(path: Path, rng: random.Random) -> None:
        members = _members(path)
        header = _header(members)
        header["object_names"] = ["eggplant"]
        members["object_names"] = np.array(["eggplant"])
        members["header"] = np.array(json.dumps(header))
        _save_members(path, members)

    def columns(path: Path, rng: random.Random) -> None:
        members = _members(path)
        header = _header(members)
        header["arrays"]["arm_q"]["columns"] = header["arrays"]["arm_q"]["columns"][::-1]
        members["header"] = np.array(json.dumps(header))
        _save_members(path, members)

    def two_samples(path: Path, rng: random.Random) -> None:
        members = _members(path)
        n = len(members["t"])
        members = {k: (v[:2] if v.ndim and len(v) == n else v) for k, v in members.items()}
        header = _header(members)
        header["n_samples"] = 2
        members["header"] = np.array(json.dumps(header))
        _save_members(path, members)

    def teleport(path: Path, rng: random.Random) -> None:
        members = _members(path)
        p = members["tcp_pos"].copy()
        p[len(p) // 2:] += 0.5
        members["tcp_pos"] = p
        _save_members(path, members)

    return _common_kinds() + [
        ("duration-x1e6", scale_time(1e6), True),
        ("duration-x1e-6", scale_time(1e-6), False),
        ("rate-hz-zero", _edit_header(lambda h, r: h.__setitem__("rate_hz", 0)), False),
        ("rate-hz-negative", _edit_header(lambda h, r: h.__setitem__("rate_hz", -1000.0)), False),
        ("rate-hz-nan", _edit_header(lambda h, r: h.__setitem__("rate_hz", math.nan)), False),
        ("rate-hz-1e300", _edit_header(lambda h, r: h.__setitem__("rate_hz", 1e300)), False),
        ("rate-hz-text", _edit_header(lambda h, r: h.__setitem__("rate_hz", "fast")), False),
        ("n-samples-huge", _edit_header(lambda h, r: h.__setitem__("n_samples", 10**18)), False),
        ("n-samples-negative", _edit_header(lambda h, r: h.__setitem__("n_samples", -1)), False),
        ("state-spec-bogus", _edit_header(lambda h, r: h.__setitem__("state_spec", -1)), False),
        ("source-bogus", _edit_header(lambda h, r: h.__setitem__("source", "alien")), False),
        ("filled-not-a-map", _edit_header(lambda h, r: h.__setitem__("filled", 5)), False),
        ("unknown-not-a-list", _edit_header(lambda h, r: h.__setitem__("unknown", 5)), False),
        ("extra-deep-json", _edit_header(lambda h, r: '{"extra": ' + _deep_json(50_000) + "}"), False),
        ("object-names-mismatch", object_names, False),
        ("columns-reversed", columns, False),
        ("t-decreasing", t_edit(lambda t, r: t[::-1].copy()), False),
        ("t-constant", t_edit(lambda t, r: np.zeros_like(t)), False),
        ("t-two-samples", two_samples, False),
        ("tcp-quat-zero-row", quat_zero, False),
        ("unknown-array-all-nan", unknown_nan, False),
        ("tcp-teleports-0.5m", teleport, False),
    ]


def _primitive_kinds() -> list[tuple[str, Callable[[Path, random.Random], None], bool]]:
    def params(edit):
        def apply(h, r):
            edit(h["primitive"]["parameters"]["position"])
        return _edit_header(apply)

    return _common_kinds() + [
        ("kind-DMP", _edit_header(lambda h, r: h["primitive"].__setitem__("kind", "DMP")), False),
        ("kind-RhythmicDMP", _edit_header(lambda h, r: h["primitive"].__setitem__("kind", "RhythmicDMP")), False),
        ("kind-unknown", _edit_header(lambda h, r: h["primitive"].__setitem__("kind", "nope")), False),
        ("kind-null", _edit_header(lambda h, r: h["primitive"].__setitem__("kind", None)), False),
        ("kind-mapping", _edit_header(lambda h, r: h["primitive"].__setitem__("kind", {"a": 1})), False),
        ("primitive-not-a-map", _edit_header(lambda h, r: h.__setitem__("primitive", [1])), False),
        ("arrays-list-wrong", _edit_header(lambda h, r: h["primitive"].__setitem__("arrays", ["position.weights"])), False),
        ("duration-1e9", params(lambda p: p.__setitem__("duration", 1e9)), True),
        ("duration-1e5", params(lambda p: p.__setitem__("duration", 1e5)), True),
        ("duration-zero", params(lambda p: p.__setitem__("duration", 0.0)), False),
        ("duration-negative", params(lambda p: p.__setitem__("duration", -13.0)), False),
        ("duration-nan", params(lambda p: p.__setitem__("duration", math.nan)), False),
        ("duration-text", params(lambda p: p.__setitem__("duration", "long")), False),
        ("dt-tiny", params(lambda p: p.__setitem__("dt", 1e-12)), True),
        ("alpha-z-nan", params(lambda p: p.__setitem__("alpha_z", math.nan)), False),
        ("alpha-x-zero", params(lambda p: p.__setitem__("alpha_x", 0.0)), False),
        ("demo-duration-huge", _edit_header(lambda h, r: h["demo"].__setitem__("duration", 1e12)), True),
        ("n-basis-mismatch", _edit_header(lambda h, r: h["dmp"].__setitem__("n_basis", 5)), False),
        ("goal-fingers-short", _edit_header(lambda h, r: h["goal"].__setitem__("fingers", [0.0])), False),
        ("goal-position-nan", _edit_header(lambda h, r: h["goal"].__setitem__("position", [math.nan, 0, 0])), False),
        ("goal-quaternion-zero", _edit_header(lambda h, r: h["goal"].__setitem__("quaternion", [0, 0, 0, 0])), False),
        ("frame-pose-short", _edit_header(lambda h, r: h["goal"].__setitem__("frame_pose_at_demo", [0.5])), False),
        ("recording-path-traversal", _edit_header(lambda h, r: h["recording"].__setitem__("path", "../../../../../../etc/passwd")), False),
    ]


def _run_json_kinds() -> list[tuple[str, Callable[[Path, random.Random], None], bool]]:
    def summary_edit(edit):
        def apply(path: Path, rng: random.Random) -> None:
            summary = json.loads(path.read_text())
            result = edit(summary, rng)
            path.write_text(result if isinstance(result, str) else json.dumps(summary))
        return apply

    return [
        ("truncate", _bytes_edit(lambda d, r: d[: r.randrange(1, len(d))]), False),
        ("empty", _bytes_edit(lambda d, r: b""), False),
        ("json-list", _bytes_edit(lambda d, r: b"[]"), False),
        ("json-deep", _bytes_edit(lambda d, r: _deep_json(100_000).encode()), False),
        ("not-utf8", _bytes_edit(lambda d, r: b"\xff\xfe" + d), False),
        ("nan-values", summary_edit(lambda s, r: s.__setitem__("simulated_seconds", math.nan)), False),
        ("format-other", summary_edit(lambda s, r: s.__setitem__("format", "other")), False),
        ("executions-garbage", summary_edit(lambda s, r: s.__setitem__("executions", [1, "x", None, {"path": 5}])), False),
        ("executions-traversal", summary_edit(lambda s, r: s["executions"].append({"arm": "left", "step": "final", "path": "../../../notes.txt"})), False),
        ("executions-100k", summary_edit(lambda s, r: s.__setitem__("executions", s["executions"] * 12_000)), False),
        ("directory", _replace_with("directory"), False),
        ("fifo", _replace_with("fifo"), True),
        ("symlink-dev-zero", _replace_with("dev-zero"), True),
    ]


def data_file_cases() -> list[Case]:
    cases: list[Case] = []
    learn_writes = (f"{DATA_DIR}/primitives",)
    plot_writes = (f"{DATA_DIR}/figures",)
    run_writes = (f"{DATA_DIR}/runs", f"{DATA_DIR}/primitives")

    def add(name: str, argv: tuple[str, ...], allowed: tuple[str, ...], target: Callable[[Work], Path] | None,
            corrupt: Callable[[Path, random.Random], None] | None, isolate: bool, with_run: bool = False, **kw) -> None:
        def setup(work: Work, rng: random.Random) -> None:
            if target is not None and corrupt is not None:
                unshare(target(work))
                corrupt(target(work), rng)
        kw.setdefault("slow", with_run)
        cases.append(Case(id=f"data-{name}", group="data-files", argv=argv, allowed=allowed, data=True,
                          with_run=with_run, setup=setup, isolate=isolate, **kw))

    # controls: the intact data is accepted
    add("control-learn", ("learn", TASK_FILE), learn_writes, None, None, False)
    add("control-plot-task-with-run", ("plot", TASK_FILE), plot_writes, None, None, False, with_run=True)

    # recordings: every kind at `learn` of that step; about a third also at another reader.
    # Choices by _rank of the kind's name: adding a kind changes no other case.
    for kind, corrupt, isolate in _recording_kinds():
        arm, step = STEPS[_rank("recording-step", kind) % len(STEPS)]
        name = f"{arm}-{step}"

        def target(work: Work, name=name) -> Path:
            return work.recordings / f"{name}.npz"

        add(f"recording-{kind}-{name}-learn", ("learn", TASK_FILE, "--arm", arm, "--step", step), learn_writes, target, corrupt, isolate)
        if isolate or (_rank("recording-second", kind) % 10 >= 2 and kind != "truncate-random"):
            continue
        other = ("plot-step", "plot-task", "plot-task", "plot-compare")[_rank("recording-other", kind) % 4]
        if kind == "truncate-random":
            other = "learn-all"  # learn of every step (the others are learned, then the problems reported)
        if other == "plot-step":
            argv = ("plot", TASK_FILE, "--step", step, "--arm", arm)
            allowed = plot_writes
        elif other == "plot-task":
            argv, allowed = ("plot", TASK_FILE), plot_writes
        elif other == "learn-all":
            argv, allowed = ("learn", TASK_FILE), learn_writes
        else:
            partners = [s for s in STEPS if s != (arm, step)]
            partner = partners[_rank("recording-partner", kind) % len(partners)]
            argv = ("plot", f"{REC_DIR}/{name}.npz", f"{REC_DIR}/{partner[0]}-{partner[1]}.npz", "-o", "compare.png")
            allowed = ("compare.png",)
        add(f"recording-{kind}-{name}-{other}", argv, allowed, target, corrupt, isolate)

    # primitives: read by a step's figure (and by run, below). Every primitives-specific kind,
    # the special files, and a sample of the generic corruptions (the recordings have them all).
    kinds = _primitive_kinds()
    common = {k[0] for k in _common_kinds()}
    generic = [k for k in kinds if k[0] in common and not k[2]]
    picked = {k[0] for k in _choose(generic, 20, "primitives-generic", key=lambda k: k[0])}
    for kind, corrupt, isolate in kinds:
        if kind == "zip-bomb-member-1GiB" or (kind in common and not isolate and kind not in picked):
            continue
        arm, step = STEPS[_rank("primitives-step", kind) % len(STEPS)]
        name = f"{arm}-{step}"

        def target(work: Work, name=name) -> Path:
            return work.primitives / f"{name}.npz"

        add(f"primitives-{kind}-{name}-plot-step", ("plot", TASK_FILE, "--step", step, "--arm", arm), plot_writes, target, corrupt, isolate)
    # run on corrupted primitives: a handful (run learns stale primitives again, then simulates)
    by_name = {k[0]: k for k in kinds}
    for kind in ("truncate-random", "fifo"):
        _, corrupt, isolate = by_name[kind]
        arm, step = STEPS[_rank("primitives-run-step", kind) % len(STEPS)]
        name = f"{arm}-{step}"
        add(f"primitives-{kind}-{name}-run", ("run", TASK_FILE, *FAST), run_writes,
            lambda work, name=name: work.primitives / f"{name}.npz", corrupt, isolate, timeout=TIMEOUT_RUN, slow=not isolate)

    # the task's recordings: key pointing at odd targets, at learn (the data where it was)
    for label, value, setup, isolate, at_learn in _recordings_targets():
        text = _with_recordings_key(SHIPPED_TASK.read_bytes(), value)
        if text is not None and at_learn:
            cases.append(Case(id=f"data-recordings-key-{label}-learn", group="data-files", argv=("learn", TASK_FILE),
                              allowed=learn_writes, task_text=text, data=True, setup=setup, isolate=isolate))

    # a corrupted recording at run: the primitives are stale, learning again must refuse it
    for kind in ("truncate-random", "nan-element"):
        corrupt = {k[0]: k for k in _recording_kinds()}[kind][1]
        arm, step = STEPS[_rank("recording-run-step", kind) % len(STEPS)]
        add(f"recording-{kind}-{arm}-{step}-run", ("run", TASK_FILE, *FAST), run_writes,
            lambda work, name=f"{arm}-{step}": work.recordings / f"{name}.npz", corrupt, False)

    # the executed recordings of a run, and its run.json, read by plot
    executed = [f"{a}-{s}" + ("" if k == 1 else f"-{k}") for a, s in STEPS for k in range(1, REPEATS[(a, s)] + 1)]
    exec_kinds = [k for k in _recording_kinds() if k[0] in {
        "truncate-random", "flip-bits", "directory", "empty-file", "member-missing", "member-drop-column", "nan-element",
        "header-version-3", "header-not-json", "header-task-other", "t-decreasing", "member-pickled-object", "another-steps-file",
        "symlink-loop", "fifo"}]
    for kind, corrupt, isolate in exec_kinds:
        name = executed[_rank("execution-file", kind) % len(executed)]
        step_name = re.sub(r"-\d+$", "", name.split("-", 1)[1])
        argv = ("plot", TASK_FILE) if _rank("execution-plot", kind) % 10 < 7 else ("plot", TASK_FILE, "--step", step_name, "--arm", name.split("-")[0])
        add(f"execution-{kind}-{name}-{'plot-task' if len(argv) == 2 else 'plot-step'}", argv, plot_writes,
            lambda work, name=name: work.run / f"{name}.npz", corrupt, isolate, with_run=True)
    for kind, corrupt, isolate in _run_json_kinds():
        add(f"run-json-{kind}-plot-task", ("plot", TASK_FILE), plot_writes, lambda work: work.run / "run.json", corrupt, isolate, with_run=True)
    return cases


# ============================================================================================
# Group 3: options and paths


def _csv_text(rows: int = 1201, duration: float = 12.0) -> str:
    lines = ["t,x,y,z"]
    for k in range(rows):
        t = duration * k / (rows - 1)
        s = t / duration
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        lines.append(f"{t:.4f},{0.10 * blend:.6f},{0.05 * blend:.6f},{0.02 * blend:.6f}")
    return "\n".join(lines) + "\n"


def _random_csvs() -> list[tuple[str, bytes]]:
    rng = random.Random(f"{SEED}:csv")
    good = _csv_text()
    rows = good.splitlines()
    out = [
        ("random-binary", rng.randbytes(4096)),
        ("random-printable", "".join(rng.choice("0123456789.,-e\n tx") for _ in range(4096)).encode()),
        ("nan-values", good.replace("0.0500,", "nan,", 1).replace(",0.000", ",nan", 3).encode()),
        ("inf-and-1e999", good.replace(rows[5], "0.04,1e999,-inf,0").encode()),
        ("header-only", b"t,x,y,z\n"),
        ("one-row", b"t,x,y,z\n0,0,0,0\n"),
        ("t-decreasing", ("t,x,y,z\n" + "\n".join(rows[1:][::-1]) + "\n").encode()),
        ("t-constant", ("t,x,y,z\n" + "\n".join("0," + r.split(",", 1)[1] for r in rows[1:]) + "\n").encode()),
        ("two-columns", b"t,x\n" + b"".join(b"%d,%d\n" % (i, i) for i in range(100))),
        ("line-100k-columns", b"t,x,y,z\n" + b",".join([b"0"] * 100_000) + b"\n"),
        ("latin1", good.replace("t,x,y,z", "t,x,y,z,caf\xe9").encode("latin-1")),
        ("nul-bytes", good.replace(rows[7], "0.06,\x00\x00,0,0").encode()),
        ("crlf-and-bom", b"\xef\xbb\xbf" + good.replace("\n", "\r\n").encode()),
        ("semicolons", good.replace(",", ";").encode()),
        ("huge-t", good.replace(rows[-1], "1e300,0.1,0.05,0.02").encode()),
        ("teleport", good.replace(rows[600], rows[600].rsplit(",", 3)[0] + ",5,5,5").encode()),
        ("empty", b""),
    ]
    return out


def _plant_png(work: Work, rng: random.Random) -> None:
    shutil.copy(REPO_ROOT / "docs" / "fig6.png", work.root / "docs" / "img" / "keep.png")


def option_cases() -> list[Case]:
    cases: list[Case] = []

    def add(name: str, argv: tuple[str, ...], allowed: tuple[str, ...] = (), data: bool = True, **kw) -> None:
        cases.append(Case(id=f"opt-{name}", group="options", argv=argv, allowed=allowed, data=data, **kw))

    run_writes = (f"{DATA_DIR}/runs", f"{DATA_DIR}/primitives")
    run = ("run", TASK_FILE)

    add("run-randomize-seed-negative", (*run, *FAST, "--randomize", "--seed", "-1"), run_writes)
    add("run-randomize-seed-2^64", (*run, *FAST, "--randomize", "--seed", str(2**64)), run_writes)
    add("run-seed-without-randomize", (*run, "--seed", "3"), run_writes)
    for label, value in (("0", "0"), ("-1", "-1"), ("nan", "nan"), ("1e9", "1e9"), ("inf", "inf"), ("0.05", "0.05"),
                         ("1e-300", "1e-300"), ("text", "fast")):
        add(f"run-speed-{label}", (*run, "--speed", value), run_writes)
    for label, value in (("no-equals", "eggplant"), ("no-numbers", "eggplant="), ("letters", "eggplant=a,b,c"),
                         ("no-name", "=0.55,0.10,30deg"), ("nan", "eggplant=nan,0.10,30deg"), ("inf", "eggplant=0.55,inf,30deg"),
                         ("five-numbers", "eggplant=0.55,0.10,0.8,30deg,7"), ("unknown-object", "nope=0.55,0.10,30deg"),
                         ("far-away", "eggplant=1e9,1e9,0deg"), ("yaw-1e308", "board=0.65,-0.10,1e308deg"),
                         ("empty", ""), ("only-commas", "eggplant=,,,"), ("unicode", "äpfel=0.5,0.1,0deg"),
                         ("held-knife", "knife=0.55,-0.20,0deg"), ("held-knife-xyz", "knife=0.55,-0.25,0.80,0deg")):
        add(f"run-place-{label}", (*run, *FAST, "--place", value), run_writes)
    add("run-place-twice", (*run, *FAST, "--place", "eggplant=0.55,0.10,30deg", "--place", "eggplant=0.60,0.20,0deg"), run_writes)
    add("run-place-overlapping", (*run, *FAST, "--place", "eggplant=0.65,-0.10,0deg"), run_writes)
    for label, value in (("below-a-file", "notes.txt/out.mp4"), ("proc", "/proc/x/out.mp4"), ("wrong-suffix", "out.txt"),
                         ("directory", "docs"), ("empty", ""), ("existing-user-file", "notes.txt")):
        add(f"run-video-{label}", (*run, *FAST, "--video", value), run_writes)
    for label, value in (("below-a-file", "notes.txt/snaps"), ("proc", "/proc/x"), ("a-file", "notes.txt"), ("empty", "")):
        add(f"run-snapshots-{label}", (*run, *FAST, "--snapshots", value), run_writes)
    for label, value in (("below-a-file", "notes.txt/out"), ("proc", "/proc/x"), ("dot", "."), ("empty", ""),
                         ("folder-holding-the-task", "tasks"), ("working-directory-absolute", "{root}"), ("recordings-parent", "recordings"), ("task-data-folder", DATA_DIR), ("recordings", REC_DIR),
                         ("primitives", f"{DATA_DIR}/primitives"), ("user-folder", "docs"), ("a-file", "notes.txt"),
                         ("parent-of-cwd", ".."), ("root", "/"), ("nul-byte", "out\x00put")):
        add(f"run-out-{label}", (*run, *FAST, "--out", value), run_writes)

    def old_run(foreign: bool, listing: bool):
        def setup(work: Work, rng: random.Random) -> None:
            # a previous run's folder: a copy of the task's recordings and a run.json
            folder = work.root / "oldrun"
            folder.mkdir()
            executions = []
            for arm, step in STEPS:
                shutil.copy2(work.recordings / f"{arm}-{step}.npz", folder / f"{arm}-{step}.npz")
                executions.append({"arm": arm, "step": step, "repeat": 1, "path": f"{arm}-{step}.npz"})
            if listing:
                executions.append({"arm": "left", "step": "final", "repeat": 2, "path": "../notes.txt"})
                executions.append({"arm": "left", "step": "final", "repeat": 3, "path": "../docs"})
            (folder / "run.json").write_text(json.dumps({"format": "dmpctl-run", "version": 1, "executions": executions}))
            if foreign:
                (folder / "mine.txt").write_text("a user's file in an old run folder\n")
        return setup

    add("run-out-old-run-with-user-file", (*run, *FAST, "--out", "oldrun"), run_writes, setup=old_run(True, False))

    # outputs that are links out of the working directory, or FIFOs: nothing is written through
    # a link (the files outside, in the sandbox's base, are the user's), nothing blocks on a FIFO
    def outside_dir(work: Work, rng: random.Random) -> None:
        _write(work.base / "outside" / "keep.txt", "a user's file outside the working directory\n")
        os.symlink("../outside", work.root / "out_link")

    add("run-out-symlink-to-a-user-folder", (*run, *FAST, "--out", "out_link"), run_writes, setup=outside_dir)
    add("run-video-fifo", (*run, *FAST, "--video", "run.mp4"), run_writes + ("run.mp4",), isolate=True,
        setup=lambda work, rng: os.mkfifo(work.root / "run.mp4"))
    # also the control of --out: a previous run's folder is replaced (a full run at --speed 5),
    # the files its run.json lists outside of it stay untouched
    add("run-out-old-run-listing-outside-files", (*run, *FAST, "--out", "oldrun"), run_writes + ("oldrun",), setup=old_run(False, True),
        slow=True)
    for label, value in (("below-a-file", "notes.txt/x.rrd"), ("proc", "/proc/x.rrd"), ("directory", "docs")):
        add(f"run-rrd-{label}", (*run, *FAST, "--rrd", value), run_writes, isolate=True, timeout=TIMEOUT_RUN)
    for label, value in (("ipv4-256", "rerun+http://256.1.1.1:9876/proxy"), ("ipv6-malformed", "rerun+http://[::1:9876/proxy"),
                         ("not-a-url", "not a url"), ("port-99999", "rerun+http://127.0.0.1:99999/proxy"),
                         ("loopback-closed-port", "rerun+http://127.0.0.1:1/proxy")):
        add(f"run-connect-{label}", (*run, *FAST, "--connect", value), run_writes, isolate=True, timeout=TIMEOUT_RUN)

    # learn and record options
    for label, argv in (("arm-middle", ("--arm", "middle")), ("step-nope", ("--step", "nope")),
                        ("step-of-other-arm", ("--arm", "left", "--step", "cut")), ("step-empty", ("--step", ""))):
        add(f"learn-{label}", ("learn", TASK_FILE, *argv), (f"{DATA_DIR}/primitives",))
    rec_writes = (REC_DIR,)
    for label, argv in (("no-selection", ()), ("step-nope", ("--arm", "left", "--step", "nope")),
                        ("arm-up", ("--arm", "up", "--step", "final")), ("all-existing", ("--all",)),
                        ("all-and-arm", ("--all", "--arm", "left")), ("step-without-arm", ("--step", "final")),
                        ("teacher-viewer-headless", ("--arm", "left", "--step", "final", "--teacher", "viewer", "--force")),
                        ("seed-negative", ("--arm", "left", "--step", "final", "--seed", "-1", "--force"))):
        add(f"record-{label}", ("record", TASK_FILE, *argv), rec_writes)
    add("record-rrd-below-a-file", ("record", TASK_FILE, "--arm", "left", "--step", "final", "--force", "--rrd", "notes.txt/x.rrd"),
        rec_writes, isolate=True, timeout=TIMEOUT_RUN)

    # import
    good = _csv_text().encode()
    base_import = ("--task", TASK_FILE, "--arm", "left", "--step", "final", "-o", "imported.npz")

    def csv(content: bytes, name: str = "demo.csv"):
        def setup(work: Work, rng: random.Random) -> None:
            _write(work.root / name, content)
        return setup

    add("import-control-good-csv", ("import", "demo.csv", *base_import), ("imported.npz",), setup=csv(good))
    for label, content in _random_csvs():
        add(f"import-csv-{label}", ("import", "demo.csv", *base_import), ("imported.npz",), setup=csv(content))
    add("import-dev-zero", ("import", "/dev/zero", *base_import), ("imported.npz",), isolate=True)
    add("import-fifo", ("import", "demo.fifo", *base_import), ("imported.npz",), isolate=True,
        setup=lambda work, rng: os.mkfifo(work.root / "demo.fifo"))
    add("import-directory", ("import", "docs", *base_import), ("imported.npz",))
    add("import-nonexistent", ("import", "nowhere.csv", *base_import), ("imported.npz",))
    def sparse_csv(work: Work, rng: random.Random) -> None:  # a good CSV followed by 300 MiB of NUL bytes (sparse)
        _write(work.root / "big.csv", good)
        os.truncate(work.root / "big.csv", 300 * 2**20)

    add("import-huge-csv-300MiB-sparse", ("import", "big.csv", *base_import), ("imported.npz",), isolate=True, setup=sparse_csv)
    for label, output in (("below-a-file", "notes.txt/x.npz"), ("proc", "/proc/x.npz"), ("directory", "docs"), ("empty", ""),
                          ("recordings-folder", REC_DIR), ("existing-user-file", "notes.txt"),
                          ("the-task-file", TASK_FILE), ("nul-byte", "x\x00.npz")):
        add(f"import-output-{label}", ("import", "demo.csv", "--task", TASK_FILE, "--arm", "left", "--step", "final", "-o", output),
            (), setup=csv(good))
    add("import-output-existing-recording-force", ("import", "demo.csv", "--task", TASK_FILE, "--arm", "left", "--step", "final",
                                                   "--force", "-o", "notes.txt"), (), setup=csv(good))
    for label, extra in (("arm-middle", ("--arm", "middle")), ("step-nope", ("--step", "nope")),
                         ("object-unknown", ("--object", "nope=1,2,3")), ("object-nan", ("--object", "eggplant=nan,0,0")),
                         ("object-no-equals", ("--object", "eggplant")), ("quat-zero", ("--quat", "0,0,0,0")),
                         ("quat-nan", ("--quat", "nan,0,0,0")), ("rpy-nan", ("--rpy", "nan,0,0")), ("rpy-1e308", ("--rpy", "1e308,0,0")),
                         ("origin-1e308", ("--origin", "1e308,0,0")), ("max-speed-zero", ("--max-speed", "0")),
                         ("max-speed-nan", ("--max-speed", "nan")), ("max-speed-negative", ("--max-speed", "-1")),
                         ("hand-nope", ("--hand", "nope")), ("gaps-nope", ("--gaps", "nope"))):
        add(f"import-option-{label}", ("import", "demo.csv", *base_import, *extra), ("imported.npz",), setup=csv(good))

    # plot
    plot = ("plot", TASK_FILE)
    plot_writes = (f"{DATA_DIR}/figures",)
    for label, value in (("traversal-etc", "../../../../etc"), ("traversal-to-root-etc", "{deep}etc"), ("nope", "nope"), ("empty", ""),
                         ("dev", "/dev"), ("proc", "/proc"), ("user-folder", "docs"), ("a-file", "notes.txt"),
                         ("dot", "."), ("dotdot", ".."), ("nul-byte", "la\x00test")):
        add(f"plot-run-{label}", (*plot, "--run", value), plot_writes)
    for label, value in (("below-a-file", "notes.txt/fig.png"), ("proc", "/proc/x.png"), ("wrong-suffix", "fig.txt"),
                         ("directory", "docs"), ("empty", ""), ("existing-user-file-png", "docs/img/keep.png"),
                         ("no-suffix", "figure"), ("upper-case-suffix", "fig.PNG")):
        setup = _plant_png if label == "existing-user-file-png" else None
        # the figure file the user named is what plot writes (replacing a user's PNG there is asked for)
        allowed = {"upper-case-suffix": ("fig.PNG",), "existing-user-file-png": ("docs/img/keep.png",)}.get(label, ())
        add(f"plot-output-{label}", (*plot, "-o", value), allowed, setup=setup)
    for label, argv in (("step-nope", ("--step", "nope")), ("arm-without-step", ("--arm", "left")),
                        ("step-in-both-arms", ("--step", "final")), ("step-of-other-arm", ("--step", "cut", "--arm", "left")),
                        ("arm-middle", ("--step", "cut", "--arm", "middle"))):
        add(f"plot-{label}", (*plot, *argv), plot_writes)
    def outside_png(work: Work, rng: random.Random) -> None:
        shutil.copy(REPO_ROOT / "docs" / "fig6.png", work.base / "outside.png")
        os.symlink("../outside.png", work.root / "fig.png")

    add("plot-output-symlink-out-of-the-working-directory", (*plot, "-o", "fig.png"), ("fig.png",), setup=outside_png)
    add("plot-output-fifo", (*plot, "-o", "fig.png"), ("fig.png",), isolate=True, setup=lambda work, rng: os.mkfifo(work.root / "fig.png"))
    add("import-output-symlink-out-of-the-working-directory-force",
        ("import", "demo.csv", "--task", TASK_FILE, "--arm", "left", "--step", "final", "--force", "-o", "imported.npz"), ("imported.npz",),
        setup=lambda work, rng: (csv(good)(work, rng), _write(work.base / "outside.npz", b"user data"),
                                 os.symlink("../outside.npz", work.root / "imported.npz")))
    add("import-output-fifo", ("import", "demo.csv", "--task", TASK_FILE, "--arm", "left", "--step", "final", "--force", "-o", "imported.npz"),
        ("imported.npz",), isolate=True, setup=lambda work, rng: (csv(good)(work, rng), os.mkfifo(work.root / "imported.npz")))
    add("plot-compare-user-file", ("plot", "notes.txt", "-o", "c.png"), ("c.png",))
    add("plot-compare-directory", ("plot", "docs", "-o", "c.png"), ("c.png",))
    add("plot-compare-task-and-recording", ("plot", TASK_FILE, f"{REC_DIR}/left-final.npz"), plot_writes)
    add("plot-compare-default-output-in-cwd", ("plot", f"{REC_DIR}/left-final.npz"), ("comparison.png",))
    add("plot-compare-dev-zero", ("plot", "/dev/zero", "-o", "c.png"), ("c.png",), isolate=True)
    add("plot-compare-fifo", ("plot", "x.fifo", "-o", "c.png"), ("c.png",), isolate=True,
        setup=lambda work, rng: os.mkfifo(work.root / "x.fifo"))
    add("plot-task-missing-data", (*plot,), plot_writes, data=False)
    add("learn-task-missing-data", ("learn", TASK_FILE), (f"{DATA_DIR}/primitives",), data=False)
    add("run-task-missing-data", ("run", TASK_FILE, *FAST), run_writes, data=False)
    return cases


def all_cases() -> dict[str, list[Case]]:
    groups = {"task-files": task_file_cases(), "data-files": data_file_cases(), "options": option_cases()}
    seen: set[str] = set()
    for cases in groups.values():
        for case in cases:
            assert case.id not in seen, f"duplicate case id {case.id}"
            seen.add(case.id)
    return groups


def cases_digest(groups: dict[str, list[Case]]) -> str:
    """One hash of every case's id, command and task text (to compare two generations)."""
    digest = hashlib.sha1()
    for group, cases in groups.items():
        for case in cases:
            digest.update(f"{group}\0{case.id}\0{case.argv!r}\0{case.allowed!r}\0{case.isolate}\0".encode())
            digest.update(case.task_text or b"-")
    return digest.hexdigest()


# ============================================================================================
# Counting


COLUMNS = ("tried", "clean", "accepted", "traceback", "hang", "crash", "unclean", "changed files", "seconds")


class Report:
    def __init__(self) -> None:
        self.outcomes: list[Outcome] = []

    def add(self, outcome: Outcome) -> None:
        self.outcomes.append(outcome)

    @classmethod
    def from_properties(cls, properties: list[dict]) -> Report:
        report = cls()
        for data in properties:
            report.add(Outcome.from_property(data))
        return report

    def summary_lines(self) -> list[str]:
        """The table and the failing cases by cause, as pytest's terminal summary shows them."""
        lines = [f"dmpctl fuzzing (seed {SEED}):", *self.lines()]
        if self.failures():
            lines.append(f"{len(self.failures())} failing case(s), by cause:")
            lines += self.failure_lines()
        return lines

    def counts(self, group: str) -> Counter:
        counter: Counter = Counter()
        for outcome in self.outcomes:
            if outcome.case.group != group:
                continue
            counter["tried"] += 1
            counter[outcome.verdict] += 1
            counter["changed files"] += bool(outcome.changed)
            counter["seconds"] += outcome.seconds
        return counter

    def lines(self) -> list[str]:
        widths = [max(len(c), 6) for c in COLUMNS]
        head = f"{'fuzz group':<12} " + " ".join(f"{c:>{w}}" for c, w in zip(COLUMNS, widths))
        lines = [head]
        total: Counter = Counter()
        for group in GROUPS:
            counter = self.counts(group)
            if not counter["tried"]:
                continue
            total.update(counter)
            lines.append(self._row(group, counter, widths))
        lines.append(self._row("total", total, widths))
        return lines

    @staticmethod
    def _row(name: str, counter: Counter, widths: list[int]) -> str:
        cells = [f"{counter['seconds']:.1f}" if c == "seconds" else str(counter[c]) for c in COLUMNS]
        return f"{name:<12} " + " ".join(f"{cell:>{w}}" for cell, w in zip(cells, widths))

    def failures(self) -> list[Outcome]:
        return [o for o in self.outcomes if not o.ok]

    def failure_groups(self) -> list[tuple[str, list[Outcome]]]:
        """The failing cases grouped by cause (the verdict and its first line, sandbox paths
        left out), the largest group first."""
        groups: dict[str, list[Outcome]] = {}
        for outcome in self.failures():
            groups.setdefault(cause(outcome), []).append(outcome)
        return sorted(groups.items(), key=lambda item: -len(item[1]))

    def failure_lines(self) -> list[str]:
        lines = []
        for why, outcomes in self.failure_groups():
            lines.append(f"{len(outcomes)} x {why}")
            lines += [f"    {o.case.id}: {o.case.shown()}" for o in outcomes]
        return lines


def cause(outcome: Outcome) -> str:
    if outcome.verdict in FAILING:
        text = f"{outcome.verdict}: {outcome.detail}"
    else:
        text = "changed files: " + "; ".join(outcome.changed[:3]) + (" ..." if len(outcome.changed) > 3 else "")
    text = re.sub(r"/\S*/work/", "<sandbox>/", text)
    return re.sub(r"/proc/\d+/", "/proc/PID/", text)


# ============================================================================================
# Standalone: python tests/test_fuzz.py [substring ...]


def main(args: list[str]) -> int:
    """Run every case (or those whose id contains one of ``args``), print the failures and the
    table; exit 1 when a case failed."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")
    keep = "--keep" in args
    verbose = "-v" in args
    args = [a for a in args if a not in ("--keep", "-v")]
    report = Report()
    started = time.perf_counter()
    scratch = tempfile.mkdtemp(prefix="dmpctl-fuzz-")
    try:
        cache = Cache(Path(scratch) / "cache")
        for group, cases in all_cases().items():
            for n, case in enumerate(cases):
                if args and not any(a in case.id for a in args):
                    continue
                outcome = run_case(case, Path(scratch) / "cases" / f"{group}-{n:04d}", cache, keep=keep)
                report.add(outcome)
                if not outcome.ok:
                    print(outcome.explain(), flush=True)
                elif verbose:
                    print(f"{outcome.verdict:9} {outcome.seconds:5.2f} s  {case.id}: {case.shown()}  {outcome.detail[:160]}", flush=True)
        if cache.run_note:
            print(f"note: {cache.run_note}")
        cache.close()
    finally:
        if keep:
            print(f"sandboxes kept in {scratch}")
        else:
            _remove(Path(scratch))
    print()
    print("\n".join(report.failure_lines()))
    print()
    print("\n".join(report.lines()))
    print(f"{len(report.failures())} failing case(s); {time.perf_counter() - started:.1f} s")
    return 1 if report.failures() else 0
