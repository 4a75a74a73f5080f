"""Taught forces against the alternatives, on the same demonstrations and the same placements.

    python bench/bench_forces.py                 # 50 random placements per variant, 2 processes
    python bench/bench_forces.py --random 10 --jobs 1

The shipped cutting task's recordings hold what the teacher pressed with (``hand_wrench``). Each
variant is the shipped task file with one change, learned from those recordings into a scratch
folder, then run at the demonstrated placement and at ``--random`` random ones (``--randomize
--seed 0..N-1``, the same for every variant):

- ``path``: the shipped file (``dmp.forces: path``, no goal offset): the primitives learned on
  the equilibrium path x + F/K, the whole force profile;
- ``goal``: ``forces: goal``: the recorded path, its goal moved by the held force F_end/K (a
  learned goal offset);
- ``none``: ``forces: none``: the recorded path alone, no offset (what the taught press becomes
  without forces: nothing);
- ``offsets``: ``forces: none`` with the hand-tuned goal offsets the task shipped before forces
  were learned (grasp and place 1 cm down, the blade 3 cm down).

Prints one row per variant: successes, which checks failed how often, cut strokes, the mean lift
and place error, and the success ratio of each variant to ``path`` measured in this one run.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from bench_task import one_run  # noqa: E402

TASK = REPO / "tasks" / "cut_eggplant.yaml"
RECORDINGS = REPO / "recordings" / "cut_eggplant"
#: The goal offsets the shipped task had before forces were learned (by step name).
OFFSETS = {"grasp_eggplant": "[0.0, 0.0, -0.01]", "place_on_board": "[0.0, 0.0, -0.01]", "cut": "[0.0, 0.0, -0.03]"}


def variant(text: str, name: str) -> str:
    """The shipped task file's text changed into one variant (recordings: the shipped ones)."""
    text = text.replace("recordings: ../recordings/cut_eggplant", f"recordings: {RECORDINGS}")
    if name == "path":
        return text
    text, n = re.subn(r"(\n    forces: )path", rf"\g<1>{'none' if name == 'offsets' else name}", text)
    assert n == 1, "the shipped task's defaults.dmp.forces line moved"
    if name == "offsets":
        for step, offset in OFFSETS.items():
            text, n = re.subn(rf"(\n    - name: {step}\n(?:      [^\n]*\n)*?      goal:\n)", rf"\g<1>        offset: {{position: {offset}}}\n", text)
            assert n == 1, f"step {step} not found"
    return text


def prepare(name: str, folder: Path) -> Path:
    from dmpctl.task.learning import learn
    from dmpctl.task.loading import load_task

    path = folder / name / "cut_eggplant.yaml"
    path.parent.mkdir(parents=True)
    path.write_text(variant(TASK.read_text(), name))
    learn(load_task(path))
    return path


def _run(args: tuple) -> dict:
    name, task, seed = args
    row = one_run(task, name, None, (), seed)
    row["variant"] = name
    return row


def number(detail: str, pattern: str) -> float | None:
    match = re.search(pattern, detail)
    return float(match.group(1)) if match else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=50)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--variants", default="path,goal,none,offsets")
    args = parser.parse_args()
    names = args.variants.split(",")
    with tempfile.TemporaryDirectory() as scratch:
        tasks = {name: prepare(name, Path(scratch)) for name in names}
        work = [(name, tasks[name], seed) for name in names for seed in [None, *range(args.random)]]
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(_run, work))
    print(f"{'variant':<9} {'demo':>5} {'random':>9} {'ratio':>6} {'strokes':>8} {'lift mm':>8} {'place mm':>9}  failed checks (runs)")
    rates = {}
    for name in names:
        mine = [r for r in rows if r["variant"] == name]
        demo, rest = mine[0], mine[1:]
        ran = [r for r in rest if r["status"] != "refused"]
        ok = sum(r["status"] == "success" for r in ran)
        rates[name] = ok / max(len(ran), 1)
        failed = Counter(c for r in ran for c in (r["detail"].split(", ") if r["detail"] != "-" else []))
        checks = [r.get("checks", {}) for r in ran]
        lifts = [v for c in checks if (v := number(c.get("grasped and lifted", ""), r"rose (\d+) mm")) is not None]
        places = [v for c in checks if (v := number(c.get("placed on the board", ""), r"^(\d+) mm")) is not None]
        repeats = [r.get("strokes") for r in ran if r.get("strokes")]
        print(f"{name:<9} {'ok' if demo['status'] == 'success' else 'FAIL':>5} {ok:>4}/{len(ran):<4} {rates[name] / max(rates[names[0]], 1e-9):6.2f} "
              f"{(sum(repeats) / len(repeats)) if repeats else float('nan'):8.1f} {sum(lifts) / max(len(lifts), 1):8.0f} "
              f"{sum(places) / max(len(places), 1):9.0f}  {', '.join(f'{k} ({v})' for k, v in failed.most_common()) or '-'}")
    print(f"ratio: the variant's random success rate over {names[0]}'s, measured in this run")


if __name__ == "__main__":
    main()
