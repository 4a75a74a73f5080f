"""Cost of Rerun logging on the real scene (the issue's budget: ``run --rrd`` <= 10 % longer).

``--task [FILE]``: the issue's figure. The whole ``dmpctl run FILE`` (default: the shipped task)
without and with ``--rrd``, each in its own process (the command's own code, ``dmpctl.cli.app``),
in pairs whose order alternates; CPU time, not wall time (the machine is shared): the whole
command's from the OS (interpreter start and imports included), the loop's
(``execution.execute``) from ``time.process_time`` in the child; the ratio --rrd / none per
pair, and the CPU seconds of the threads Rerun starts (encoding, writing the file).

Default: the Darias scene at 1 kHz for a few simulated seconds with both arms tracking
minimum-jerk references, three ways, alternating: no logger, a logger without a sink (the
default), and a logger saving an .rrd; CPU time of the loop and of the logger's calls.

    python bench/bench_rerun.py --task [FILE] [--pairs 2]
    python bench/bench_rerun.py [--seconds 4] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def run_once(mode: str, seconds: float, directory: Path) -> tuple[float, float, int]:
    """CPU seconds of the loop (process time: flushes, close and Rerun's threads included), of the
    logger's calls alone (this thread's time), and the .rrd size."""
    from dmpctl.sim import ExecuteReference, Reference, Simulation, minimum_jerk
    from dmpctl.viz.rerun_log import RerunLogger

    sim = Simulation.load()
    logger = RerunLogger.open(save=directory / f"{mode}.rrd") if mode == "rrd" else RerunLogger.open()
    if mode != "none":
        logger.log_model(sim.model, sim.data)
    steps = 2
    per_step = int(round(seconds * 1000 / steps))
    in_logger = 0.0
    started = time.process_time()
    for k in range(steps):
        for side, sign in (("left", 1.0), ("right", -1.0)):
            p, q = sim.tcp_pose(side)
            s, _ = minimum_jerk(np.linspace(0.0, 1.0, per_step))
            target = p + s[:, None] * np.array([0.05, 0.03 * sign, -0.04 * (-1) ** k])
            sim.submit(ExecuteReference(side, Reference(target, np.tile(q, (per_step, 1)))))
        for _ in range(per_step):
            sim.step()
            if mode != "none":
                t0 = time.thread_time()
                logger.tick(sim)
                in_logger += time.thread_time() - t0
        if mode != "none":
            t0 = time.thread_time()
            for side in ("left", "right"):
                logger.step_finished(side, f"move{k}", sim.time)
            in_logger += time.thread_time() - t0
    t0 = time.thread_time()
    logger.close("outcome: benchmark")
    in_logger += time.thread_time() - t0
    cpu = time.process_time() - started
    size = (directory / f"{mode}.rrd").stat().st_size if mode == "rrd" else 0
    return cpu, in_logger, size


CHILD_ENV = {"OPENBLAS_NUM_THREADS": "1"}  # BLAS threads spinning on a shared 2-core box only add noise


def child(mode: str, task: str, out: str) -> None:
    """One ``dmpctl run TASK --out OUT/run [--rrd OUT/run.rrd]`` in this process (the command's
    own code: ``dmpctl.cli.app``), its loop (``execution.execute``) timed with process time;
    writes ``OUT/times.json``. The parent takes the whole command's CPU time from the OS."""
    import json

    from dmpctl.task import execution

    loop: dict[str, float] = {}
    execute = execution.execute

    def timed_execute(*args, **kwargs):
        cpu, main = time.process_time(), time.thread_time()
        result = execute(*args, **kwargs)
        loop.update(cpu=time.process_time() - cpu, main_thread=time.thread_time() - main,
                    simulated=result.simulated_seconds, ticks=round(result.simulated_seconds * 1000))
        return result

    execution.execute = timed_execute  # run_task calls it through the module
    parts = _measure_logger_calls() if mode == "parts" else None
    from dmpctl.cli import app

    arguments = ["run", task, "--out", str(Path(out) / "run")] + (["--rrd", str(Path(out) / "run.rrd")] if mode != "none" else [])
    try:
        app(arguments)
    except SystemExit as stop:
        code = stop.code or 0
    else:
        code = 0
    rrd = Path(out) / "run.rrd"
    run = Path(out) / "run" / "run.json"
    facts = json.loads(run.read_text()) if run.exists() else {}
    physics = {key: facts.get(key) for key in ("executions", "outcome", "stop", "simulated_seconds")}  # no wall times
    summary = {"mode": mode, "exit": code, "loop": loop, "physics": physics, "cpu": time.process_time(), "main_thread": time.thread_time(),
               "rrd_bytes": rrd.stat().st_size if rrd.exists() else 0}
    if parts is not None:
        summary["parts"] = {**parts, "tick_us": _tick_cost(Path(out) / "calibration.rrd") * 1e6}
    (Path(out) / "times.json").write_text(json.dumps(summary))


def _measure_logger_calls() -> dict[str, float]:
    """Wrap the visualizer's and the logger's calls (all but the per-tick one) to add up their
    CPU time (this thread's) by kind; ``open`` includes importing rerun."""
    from dmpctl.viz.hooks import RunVisualizer
    from dmpctl.viz.rerun_log import RerunLogger

    spent = {"open": 0.0, "start": 0.0, "step starts": 0.0, "step ends": 0.0, "close": 0.0}
    for owner, name, kind in ((RerunLogger, "open", "open"), (RunVisualizer, "on_start", "start"),
                              (RunVisualizer, "on_step_start", "step starts"), (RunVisualizer, "on_step_end", "step ends"),
                              (RunVisualizer, "close", "close")):
        function = getattr(owner, name)

        def timed(*args, _function=function, _kind=kind, **kwargs):
            started = time.thread_time()
            try:
                return _function(*args, **kwargs)
            finally:
                spent[_kind] += time.thread_time() - started

        setattr(owner, name, classmethod(lambda cls, *a, _t=timed, **k: _t(*a, **k)) if name == "open" else timed)
    return spent


def _tick_cost(path: Path, ticks: int = 20000) -> float:
    """CPU seconds of one ``RerunLogger.tick`` (the sampled ticks' copies included), timed in
    bulk on a fresh logger of the scene (wrapping every call would cost more than the call)."""
    from dmpctl.sim import Simulation
    from dmpctl.viz.rerun_log import RerunLogger

    sim = Simulation.load()
    logger = RerunLogger.open(save=path)
    logger.log_model(sim.model, sim.data)
    sim.step()
    tick = logger.tick
    started = time.thread_time()
    for _ in range(ticks):
        tick(sim)
    inside = time.thread_time() - started
    started = time.thread_time()
    for _ in range(ticks):
        pass
    empty = time.thread_time() - started
    logger.close()
    return (inside - empty) / ticks


def run_command(mode: str, task: Path, directory: Path) -> dict:
    """A child process running the command: its CPU seconds (user + system, from the OS: the
    interpreter's start and every import included) and what it measured of its loop."""
    import json
    import os
    import resource
    import subprocess

    out = Path(tempfile.mkdtemp(dir=directory, prefix=f"{mode}-"))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    completed = subprocess.run([sys.executable, __file__, "--child", mode, str(task), str(out)], cwd=REPO,
                               env={**os.environ, **CHILD_ENV}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    times = out / "times.json"
    if not times.exists():
        raise SystemExit(f"the {mode} run failed:\n{completed.stderr}")
    summary = json.loads(times.read_text())
    summary["whole"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return summary


def main_task(pairs: int, task: Path, parts: bool = True) -> None:
    """Pairs of runs without and with ``--rrd``, the order alternating; CPU-time ratios per pair."""
    rows = []
    with tempfile.TemporaryDirectory() as directory:
        for k in range(pairs):
            order = ("none", "rrd") if k % 2 == 0 else ("rrd", "none")
            runs = {mode: run_command(mode, task, Path(directory)) for mode in order}
            rows.append((order, runs["none"], runs["rrd"]))
    first = rows[0][1]
    codes = sorted({r[m]["exit"] for r in rows for m in (1, 2)})
    print(f"dmpctl run {task.relative_to(REPO) if task.is_relative_to(REPO) else task}: {first['loop']['simulated']:.1f} s simulated "
          f"({first['loop']['ticks']} ticks), exit codes {codes}; CPU seconds (whole command: the child's user+system "
          f"time from the OS; loop: time.process_time around execute), {pairs} pair(s) alternated, OPENBLAS_NUM_THREADS=1")
    print(f"{'pair':<5} {'order':<9} {'whole':>7} {'whole':>7} {'ratio':>6}   {'loop':>7} {'loop':>7} {'ratio':>6}   "
          f"{'Rerun':>7} {'rrd':>6}")
    print(f"{'':<5} {'':<9} {'no rrd':>7} {'--rrd':>7} {'':>6}   {'no rrd':>7} {'--rrd':>7} {'':>6}   {'threads':>7} {'MB':>6}")
    whole_ratios, loop_ratios = [], []
    for k, (order, none, rrd) in enumerate(rows, 1):
        whole_ratios.append(rrd["whole"] / none["whole"])
        loop_ratios.append(rrd["loop"]["cpu"] / none["loop"]["cpu"])
        rerun_threads = rrd["cpu"] - rrd["main_thread"]  # CPU of the threads Rerun started (encoding, writing)
        print(f"{k:<5} {','.join(order):<9} {none['whole']:>7.2f} {rrd['whole']:>7.2f} {whole_ratios[-1]:>6.3f}   "
              f"{none['loop']['cpu']:>7.2f} {rrd['loop']['cpu']:>7.2f} {loop_ratios[-1]:>6.3f}   "
              f"{rerun_threads:>7.2f} {rrd['rrd_bytes'] / 1e6:>6.2f}")
    same = all(r[1]["physics"] == r[2]["physics"] == rows[0][1]["physics"] for r in rows)
    print(f"{'median':<15} {'':>7} {'':>7} {statistics.median(whole_ratios):>6.3f}   {'':>7} {'':>7} "
          f"{statistics.median(loop_ratios):>6.3f}")
    # other processes only ever add CPU time (shared caches, cores): the least of each mode is the least disturbed
    best = {key: [min(r[m][key] if key == "whole" else r[m]["loop"]["cpu"] for r in rows) for m in (1, 2)] for key in ("whole", "loop")}
    print(f"{'least of each':<15} {best['whole'][0]:>7.2f} {best['whole'][1]:>7.2f} {best['whole'][1] / best['whole'][0]:>6.3f}   "
          f"{best['loop'][0]:>7.2f} {best['loop'][1]:>7.2f} {best['loop'][1] / best['loop'][0]:>6.3f}")
    print(f"the runs' executions and outcome (run.json without wall times) are {'identical' if same else 'NOT identical'} "
          "with and without --rrd")
    if parts:
        # the logger's own work, measured call by call in one more --rrd run: no other process adds to it much
        with tempfile.TemporaryDirectory() as directory:
            measured = run_command("parts", task, Path(directory))
        own = measured["parts"]
        ticks = measured["loop"]["ticks"]
        threads = measured["cpu"] - measured["main_thread"]
        tick_total = own.pop("tick_us") * 1e-6 * ticks
        total = sum(own.values()) + tick_total + threads
        in_loop = own["step starts"] + own["step ends"] + tick_total + threads
        print("the logger's own CPU seconds (one more --rrd run, call by call): "
              + ", ".join(f"{kind} {value:.3f}" for kind, value in own.items())
              + f", ticks {tick_total:.3f} ({tick_total / ticks * 1e6:.2f} µs each), Rerun's threads {threads:.3f}; "
              f"total {total:.2f} s = {100 * total / best['whole'][0]:.1f} % of the least whole run without --rrd "
              f"(in the loop {in_loop:.2f} s = {100 * in_loop / best['loop'][0]:.1f} % of its loop)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--task", nargs="?", const=str(REPO / "tasks" / "cut_eggplant.yaml"), default=None, metavar="FILE",
                        help="whole `dmpctl run FILE` (default: the shipped task) without and with --rrd")
    parser.add_argument("--pairs", type=int, default=2, help="with --task: pairs of runs (order alternates)")
    parser.add_argument("--no-parts", action="store_true", help="with --task: skip the run measuring the logger's calls")
    parser.add_argument("--child", nargs=3, metavar=("MODE", "TASK", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    if args.task:
        main_task(args.pairs, Path(args.task).resolve(), parts=not args.no_parts)
        return

    ticks = int(round(args.seconds * 1000))
    results: dict[str, list[tuple[float, float, int]]] = {"none": [], "disabled": [], "rrd": []}
    with tempfile.TemporaryDirectory() as directory:
        for _ in range(args.rounds):
            for mode in results:
                results[mode].append(run_once(mode, args.seconds, Path(directory)))
    base = statistics.median(r[0] for r in results["none"]) / ticks * 1e6
    print(f"{args.seconds:g} s simulated ({ticks} ticks), median of {args.rounds} rounds")
    print(f"{'logger':<10} {'CPU µs/tick':>12} {'logger µs/tick':>15} {'overhead':>9} {'rrd MB':>7}")
    for mode, rows in results.items():
        cpu = statistics.median(r[0] for r in rows) / ticks * 1e6
        inside = statistics.median(r[1] for r in rows) / ticks * 1e6
        size = rows[-1][2] / 1e6
        print(f"{mode:<10} {cpu:>12.1f} {inside:>15.2f} {100 * inside / base:>8.2f}% {size:>7.2f}")
    print("(logger µs/tick: its calls timed one by one, the timer's own cost and the fixed cost of close, ~20 ms, included)")


if __name__ == "__main__":
    main()
