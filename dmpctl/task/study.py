"""``dmpctl eval``: a study of many randomized runs of a task, its success rate and why it fails.

A study is N trials per setting. Trial i places the objects with the seed derived from the
study's seed and i (:func:`trial_seed`), the same placements under every setting, so settings
are compared on the same draws. Each trial is one ``dmpctl run`` into a scratch folder; its row
holds the placement, the settings, every check's result and figures, the success, the refusal
reason when the placement was refused before anything moved, and timings.

A trial's row (apart from its timings) depends only on the task, the setting and the seed, never
on the worker that ran it or how many there are. Rows are appended to ``trials.jsonl`` as they
finish (one line each, flushed): an interrupted study keeps its finished trials, and running it
again does only the rest. ``trials.csv`` and ``summary.json`` are written at the end, atomically.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import math
import os
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl.errors import DmpctlError, PlacementRefused, UsageError
from dmpctl.fileio import atomic_write_text
from dmpctl.robot.contract import SIDES
from dmpctl.task.loading import TaskFile, load_task

STUDY_FORMAT = "dmpctl-study"
STUDY_VERSION = 1
#: what a setting may change: the speed of every step, or one step's number of kernels or one
#: axis of its goal offset (``left.grasp_eggplant.n_basis``, ``left.grasp_eggplant.offset.z``)
SETTING_HELP = "speed=1,2,3 | n_basis=10,30 | kernel_width=0.5,1,2 | ARM.STEP.n_basis=10,30 | ARM.STEP.offset.(x|y|z)=-0.01,0"
#: Hz: the smoothing measure's cut-off at the demonstration's pace (a person's tremor is 8-10 Hz)
SMOOTHING_CUTOFF_HZ = 5.0


@dataclass(frozen=True)
class Sweep:
    """One swept setting: its key and the values tried."""

    key: str
    values: tuple[float, ...]


def parse_sweep(text: str, task_file: TaskFile) -> Sweep:
    """``KEY=V1,V2,...`` (see :data:`SETTING_HELP`), each key checked against the task."""
    key, sep, values = text.partition("=")
    key = key.strip()
    usage = f"--vary {text!r}: expected {SETTING_HELP}"
    if not sep:
        raise UsageError(usage)
    try:
        numbers = tuple(float(v) for v in values.split(","))
    except ValueError:
        raise UsageError(usage) from None
    if not numbers or not all(math.isfinite(v) for v in numbers) or len(set(numbers)) != len(numbers):
        raise UsageError(f"--vary {text!r}: expected distinct finite numbers after '='")
    parts = key.split(".")
    if key == "speed":
        if not all(0.05 < v <= 5.0 for v in numbers):
            raise UsageError(f"--vary {text!r}: speeds are factors in (0.05, 5]")
    elif key == "n_basis":
        if not all(v == int(v) and 3 <= v <= 300 for v in numbers):
            raise UsageError(f"--vary {text!r}: n_basis takes whole numbers from 3 to 300")
    elif key == "kernel_width":
        if not all(0.25 <= v <= 4.0 for v in numbers):
            raise UsageError(f"--vary {text!r}: kernel_width takes factors from 0.25 to 4")
    elif len(parts) in (3, 4) and parts[0] in SIDES:
        names = [s.name for s in task_file.task.steps(parts[0])]
        if parts[1] not in names:
            raise UsageError(f"--vary {text!r}: the {parts[0]} arm has no step {parts[1]!r} (known: {', '.join(names)})")
        if parts[2:] == ["n_basis"]:
            if not all(v == int(v) and 3 <= v <= 300 for v in numbers):
                raise UsageError(f"--vary {text!r}: n_basis takes whole numbers from 3 to 300")
        elif not (len(parts) == 4 and parts[2] == "offset" and parts[3] in ("x", "y", "z")) or not all(abs(v) <= 0.2 for v in numbers):
            raise UsageError(f"--vary {text!r}: expected {SETTING_HELP} (offsets in m, at most 0.2)")
    else:
        raise UsageError(usage)
    return Sweep(key, numbers)


def settings_grid(sweeps: Sequence[Sweep]) -> list[dict[str, float]]:
    """Every combination of the swept values (one empty setting without sweeps)."""
    return [dict(zip([s.key for s in sweeps], combo)) for combo in itertools.product(*[s.values for s in sweeps])]


def apply_settings(task_file: TaskFile, settings: dict[str, float]) -> tuple[TaskFile, float | None]:
    """The task with a setting's step changes, and the speed (None: the task's own)."""
    speed = settings.get("speed")
    changes = {k: v for k, v in settings.items() if k != "speed"}
    if not changes:
        return task_file, speed
    task = task_file.task.model_copy(deep=True)
    for key, value in changes.items():
        if key in ("n_basis", "kernel_width"):  # every step's
            for arm in SIDES:
                for step in task.steps(arm):
                    assert step.dmp is not None  # the task's validation fills in defaults.dmp
                    step.dmp = step.dmp.model_copy(update={key: int(value) if key == "n_basis" else float(value)})
            continue
        arm, step_name, *rest = key.split(".")
        step = next(s for s in task.steps(arm) if s.name == step_name)
        if rest == ["n_basis"]:
            assert step.dmp is not None  # the task's validation fills in defaults.dmp
            step.dmp = step.dmp.model_copy(update={"n_basis": int(value)})
        else:
            offset = list(step.goal.offset.position)
            offset["xyz".index(rest[1])] = value
            step.goal = step.goal.model_copy(update={"offset": step.goal.offset.model_copy(update={"position": tuple(offset)})})
    return dataclasses.replace(task_file, task=task), speed


def high_frequency_fraction(position: np.ndarray, rate_hz: float, cutoff_hz: float) -> float:
    """The fraction of a path's velocity power (its mean removed) above ``cutoff_hz``: the
    jitter in it. A DMP's few smooth kernels cannot follow a person's tremor (section 5.4, the
    clean-up effect)."""
    velocity = np.diff(np.asarray(position, float), axis=0) * rate_hz
    velocity -= velocity.mean(axis=0)
    power = (np.abs(np.fft.rfft(velocity, axis=0)) ** 2).sum(axis=1)
    frequency = np.fft.rfftfreq(len(velocity), 1.0 / rate_hz)
    total = power[frequency > 0].sum()
    return float(power[frequency > cutoff_hz].sum() / total) if total > 0 else 0.0


def smoothing(task_file: TaskFile, recordings: Sequence[Any]) -> dict[str, float]:
    """Per executed step, its path's jitter over its demonstration's (``high_frequency_fraction``,
    the cut-off scaled by the execution's pace: 2x runs every frequency twice as high); below 1:
    smoother than taught. The mean over the steps is ``smoothing``."""
    from dmpctl.task.recording import load

    ratios: dict[str, float] = {}
    for recording in recordings:
        key = f"smoothing:{recording.arm}.{recording.step}"
        if key in ratios or recording.n_samples < 64:
            continue
        demo = load(task_file.recording_path(recording.arm, recording.step))
        pace = (demo.duration / recording.duration) if recording.duration > 0 else 1.0
        executed = high_frequency_fraction(recording.tcp_pos, recording.rate_hz, SMOOTHING_CUTOFF_HZ * pace)
        taught = high_frequency_fraction(demo.tcp_pos, demo.rate_hz, SMOOTHING_CUTOFF_HZ)
        if taught > 0:
            ratios[key] = executed / taught
    if ratios:
        ratios["smoothing"] = float(np.mean(list(ratios.values())))
    return ratios


def trial_seed(study_seed: int, trial: int) -> int:
    """The placement seed of trial ``trial`` (SeedSequence: independent streams, < 2^63)."""
    return int(np.random.SeedSequence([study_seed, trial]).generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class TrialSpec:
    trial: int  # the placement's index (the same under every setting)
    setting: int  # index into the settings grid
    settings: dict[str, float]
    seed: int
    place: tuple[str, ...] = ()  # a grid point (``--place`` values) instead of a random draw

    @property
    def key(self) -> str:
        return f"{self.setting}:{self.trial}"


@dataclass(frozen=True)
class PlacementGrid:
    """One object placed on an ``nx`` x ``ny`` grid over its randomize bounds or over the whole
    workspace (the cell centres), at its scene yaw; the other objects stay where the scene puts them."""

    name: str
    nx: int
    ny: int
    over: str = "bounds"  # or "workspace"

    def points(self, task_file: TaskFile) -> list[tuple[str, ...]]:
        task = task_file.task
        box = task.scene.workspace if self.over == "workspace" else task.scene.objects[self.name].randomize
        assert box is not None  # parse_grid checks it
        xs = box.x[0] + (np.arange(self.nx) + 0.5) * (box.x[1] - box.x[0]) / self.nx
        ys = box.y[0] + (np.arange(self.ny) + 0.5) * (box.y[1] - box.y[0]) / self.ny
        return [(f"{self.name}={x:.4f},{y:.4f},0deg",) for x in xs for y in ys]


def parse_grid(text: str, task_file: TaskFile) -> PlacementGrid:
    """``OBJ:NXxNY`` (over its randomize bounds) or ``OBJ:NXxNY:workspace``."""
    usage = f"--grid {text!r}: expected OBJ:NXxNY[:workspace], e.g. eggplant:6x4 or eggplant:8x8:workspace"
    parts = text.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] not in ("bounds", "workspace")):
        raise UsageError(usage)
    name, size = parts[0], parts[1].lower().split("x")
    objects = task_file.task.scene.objects
    if name not in objects:
        raise UsageError(f"--grid {text!r}: no object {name!r} (known: {', '.join(objects)})")
    try:
        nx, ny = (int(v) for v in size)
    except ValueError:
        raise UsageError(usage) from None
    if not (1 <= nx <= 50 and 1 <= ny <= 50):
        raise UsageError(f"--grid {text!r}: 1 to 50 points along each axis")
    over = parts[2] if len(parts) == 3 else "bounds"
    if over == "bounds" and objects[name].randomize is None:
        raise UsageError(f"--grid {text!r}: {name} has no randomize bounds (use {name}:{nx}x{ny}:workspace)")
    return PlacementGrid(name, nx, ny, over)


def plan_trials(trials: int, seed: int, grid: list[dict[str, float]], places: list[tuple[str, ...]] | None = None) -> list[TrialSpec]:
    """Every trial of every setting: ``trials`` seeded draws, or one trial per grid point."""
    if places is not None:
        return [TrialSpec(i, k, settings, 0, place) for k, settings in enumerate(grid) for i, place in enumerate(places)]
    return [TrialSpec(i, k, settings, trial_seed(seed, i)) for k, settings in enumerate(grid) for i in range(trials)]


# --------------------------------------------------------------------------------------------
# One trial (in a worker: the task is loaded and its primitives learned once per worker)

_WORKER: dict[str, Any] = {}


def _learned_for(task_file: TaskFile, settings: dict[str, float]) -> Any:
    from dmpctl.task.learning import learn
    from dmpctl.task.staleness import load_learned

    key = json.dumps({k: v for k, v in settings.items() if k.endswith(("n_basis", "kernel_width"))}, sort_keys=True)
    cache = _WORKER.setdefault("learned", {})
    if key not in cache:
        if key == "{}":
            cache[key] = load_learned(task_file, relearn=False)[0] if _all_current(task_file) else {
                (s.arm, s.step): s for s in learn(task_file, write=False)}
        else:
            cache[key] = {(s.arm, s.step): s for s in learn(task_file, write=False)}
    return cache[key]


def _all_current(task_file: TaskFile) -> bool:
    from dmpctl.task.staleness import staleness

    return all(staleness(task_file, arm, s.name) is None for arm in SIDES for s in task_file.task.steps(arm))


def run_trial(task_path: str, spec: TrialSpec) -> dict[str, Any]:
    """One trial's row (see the module docstring)."""
    from dmpctl.task.execution import run_task

    if _WORKER.get("path") != task_path:
        _WORKER.clear()
        _WORKER["path"], _WORKER["task"] = task_path, load_task(task_path)
    base: TaskFile = _WORKER["task"]
    task_file, speed = apply_settings(base, spec.settings)
    row: dict[str, Any] = {"trial": spec.trial, "setting": spec.setting, **spec.settings, "seed": spec.seed,
                           "success": False, "refused": False, "reason": "", "first_failed": ""}
    for text in spec.place:  # a grid point's placement is known before it runs (a refused one too)
        name, _, values = text.partition("=")
        x, y, _yaw = values.split(",")
        row.update({f"{name}.x": float(x), f"{name}.y": float(y), f"{name}.yaw_deg": 0.0})
    began = time.perf_counter()
    cpu = time.process_time()
    learned = _learned_for(task_file, spec.settings)
    with tempfile.TemporaryDirectory(prefix="dmpctl-eval-") as scratch:
        try:
            if spec.place:
                result = run_task(task_file, speed=speed, place=list(spec.place), out=Path(scratch) / "run", learned=learned)
            else:
                result = run_task(task_file, speed=speed, randomize_seed=spec.seed, out=Path(scratch) / "run", learned=learned)
        except (PlacementRefused, UsageError) as refusal:  # out of reach, overlapping, off the workspace
            row.update(refused=True, reason=str(refusal))
            result = None
        except DmpctlError as error:
            row.update(reason=f"error: {error}")
            result = None
    if result is not None:
        for name, placed in result.placements.items():
            for field in ("x", "y", "yaw_deg"):
                row[f"{name}.{field}"] = placed[field]
        assert result.outcome is not None
        row["success"] = result.succeeded
        failed = result.outcome.failed()
        row["first_failed"] = failed[0].name if failed else ""
        for check in result.outcome.checks:
            row[f"check:{check.name}"] = check.passed
            for figure, value in check.figures.items():
                row[f"figure:{check.name}:{figure}"] = value
        row.update(smoothing(task_file, result.recordings))
        for recording in result.recordings:  # the cut's depth after each execution (a scene with a cutting model)
            if "cut_depth" in recording.extra:
                repeat = recording.extra.get("run", {}).get("repeat", 1)
                row[f"cut_depth:{recording.arm}.{recording.step}#{repeat}"] = recording.extra["cut_depth"]
        row["simulated_s"] = round(result.simulated_seconds, 6)
    row["wall_s"] = round(time.perf_counter() - began, 3)
    row["cpu_s"] = round(time.process_time() - cpu, 3)
    return row


#: columns that depend on the machine, not on the trial (left out of comparisons across backends)
TIMING_COLUMNS = ("wall_s", "cpu_s")


# --------------------------------------------------------------------------------------------
# The study


@dataclass
class Study:
    task_file: TaskFile
    out: Path
    trials: int
    seed: int
    sweeps: list[Sweep]
    grid_spec: PlacementGrid | None = None

    def __post_init__(self) -> None:
        if self.grid_spec is not None:  # one trial per grid point
            self.trials = self.grid_spec.nx * self.grid_spec.ny

    def header(self) -> dict[str, Any]:
        from dmpctl.task.learned import file_sha256

        return {"format": STUDY_FORMAT, "version": STUDY_VERSION, "task": str(self.task_file.path),
                "task_sha256": file_sha256(self.task_file.path, "task file"), "trials": self.trials, "seed": self.seed,
                "vary": [{"key": s.key, "values": list(s.values)} for s in self.sweeps],
                "grid": None if self.grid_spec is None else dataclasses.asdict(self.grid_spec)}

    @property
    def grid(self) -> list[dict[str, float]]:
        return settings_grid(self.sweeps)

    def done(self) -> dict[str, dict[str, Any]]:
        """The finished rows of an earlier, interrupted run of this same study (a torn last line
        is ignored); a folder holding another study or anything else is refused."""
        header_path, rows_path = self.out / "study.json", self.out / "trials.jsonl"
        if not self.out.exists():
            return {}
        if not self.out.is_dir():
            raise UsageError(f"--out {self.out}: exists and is not a folder")
        if not header_path.exists():
            if any(self.out.iterdir()):
                raise UsageError(f"--out {self.out}: a folder that holds no dmpctl study; give a new or empty one")
            return {}
        try:
            earlier = json.loads(header_path.read_text())
        except (OSError, ValueError) as error:
            raise UsageError(f"{header_path}: not a dmpctl study header ({error})") from None
        header = self.header()
        if earlier != header:
            differ = [f"{key}: {earlier.get(key)!r} in the folder, {header[key]!r} given" for key in header if earlier.get(key) != header[key]]
            raise UsageError(f"--out {self.out}: holds another study ({'; '.join(differ)}); give another folder to start a new one")
        rows: dict[str, dict[str, Any]] = {}
        if rows_path.exists():
            for line in rows_path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except ValueError:
                    continue  # the line an interrupt cut short
                rows[f"{row['setting']}:{row['trial']}"] = row
        return rows

    def run(self, jobs: int = 1, progress: Callable[[dict[str, Any], int, int], None] | None = None,
            runner: Callable[[Sequence[TrialSpec]], Iterator[dict[str, Any]]] | None = None) -> dict[str, Any]:
        """Run what is left of the study; returns the summary (also written to summary.json)."""
        done = self.done()
        self.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out / "study.json", json.dumps(self.header(), indent=1))
        places = None if self.grid_spec is None else self.grid_spec.points(self.task_file)
        specs = [s for s in plan_trials(self.trials, self.seed, self.grid, places) if s.key not in done]
        rows = dict(done)
        run = runner or (lambda todo: _pool(str(self.task_file.path), todo, jobs))
        with open(self.out / "trials.jsonl", "a") as journal:
            for row in run(specs):
                journal.write(json.dumps(row, allow_nan=False, default=float) + "\n")
                journal.flush()
                os.fsync(journal.fileno())
                rows[f"{row['setting']}:{row['trial']}"] = row
                if progress is not None:
                    progress(row, len(rows), self.trials * len(self.grid))
        ordered = sorted(rows.values(), key=lambda r: (r["setting"], r["trial"]))
        atomic_write_text(self.out / "trials.csv", to_csv(ordered))
        summary = summarize(ordered, self.grid)
        atomic_write_text(self.out / "summary.json", json.dumps(summary, indent=1, allow_nan=False))
        return summary


def _pool(task_path: str, specs: Sequence[TrialSpec], jobs: int) -> Iterator[dict[str, Any]]:
    """The trials on ``jobs`` worker processes, rows in the order they finish. Always in fresh
    spawned workers, one as well as many (each pays the imports once and keeps its compiled
    model and learned primitives), with single-threaded BLAS as ``dmpctl`` runs: a trial's
    numbers never depend on what the calling process did before or on thread scheduling."""
    import multiprocessing

    if not specs:
        return
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # read by the workers' numpy when it loads
    with ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=multiprocessing.get_context("spawn")) as pool:
        pending: set[Future] = set()
        queue = list(specs)
        while queue or pending:
            while queue and len(pending) < 2 * jobs:
                pending.add(pool.submit(run_trial, task_path, queue.pop(0)))
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()


def ray_runner(task_path: str, address: str) -> Callable[[Sequence[TrialSpec]], Iterator[dict[str, Any]]]:
    """The trials as Ray tasks (``pip install -e '.[ray]'``): ``address`` is a cluster's
    (``auto``: the one running here, ``ray start --head``) or ``local`` (a Ray of this machine's
    cores, started here). Each Ray worker keeps its loaded task and learned primitives between
    trials, with single-threaded BLAS as dmpctl runs. The task file, its recordings and
    primitives must be at the same path on every node (a shared file system)."""

    def run(specs: Sequence[TrialSpec]) -> Iterator[dict[str, Any]]:
        try:
            import ray
        except ImportError:
            raise UsageError("--ray needs Ray: pip install -e '.[ray]'") from None
        if not specs:
            return
        if not ray.is_initialized():
            env = {"env_vars": {"OPENBLAS_NUM_THREADS": "1"}}
            try:
                ray.init(address=None if address == "local" else address, runtime_env=env, log_to_driver=False,
                         include_dashboard=False)
            except (ConnectionError, ValueError, RuntimeError) as error:
                raise UsageError(f"--ray {address}: cannot connect ({error})") from None
        trial = ray.remote(num_cpus=1)(run_trial)
        pending = [trial.remote(task_path, spec) for spec in specs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    return run


def to_csv(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as CSV: the columns in the order they first appear, the simulated time and the
    timings last (whether or not the first trial ran)."""
    tail = ("simulated_s", *TIMING_COLUMNS)
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns and c not in tail]
    columns += [c for c in tail if any(c in row for row in rows)]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def wilson(successes: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate (scipy's)."""
    if n == 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    interval = binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(interval.low), float(interval.high))


def summarize(rows: Sequence[dict[str, Any]], grid: list[dict[str, float]]) -> dict[str, Any]:
    """Success rate with its interval over the trials that ran (refusals apart), per setting and
    in all, and the failures grouped by their first failing check."""

    def block(selected: list[dict[str, Any]]) -> dict[str, Any]:
        ran = [r for r in selected if not r["refused"]]
        succeeded = sum(bool(r["success"]) for r in ran)
        low, high = wilson(succeeded, len(ran))
        causes = Counter(r["first_failed"] or r["reason"] or "unknown" for r in ran if not r["success"])
        smooth = [float(r["smoothing"]) for r in ran if r.get("smoothing") not in (None, "")]
        return {"trials": len(selected), "succeeded": succeeded, "refused": len(selected) - len(ran),
                "success_rate": succeeded / len(ran) if ran else None, "ci95": [low, high],
                "failures_by_first_check": dict(causes.most_common()),
                "smoothing_mean": float(np.mean(smooth)) if smooth else None}

    per_setting = [{"settings": settings, **block([r for r in rows if r["setting"] == k])} for k, settings in enumerate(grid)]
    return {**block(list(rows)), "per_setting": per_setting}
