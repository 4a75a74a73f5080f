"""dmpctl eval: trial seeds, sweeps, the Wilson interval, resuming an interrupted study, and the
same rows whatever the number of workers."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dmpctl.errors import UsageError
from dmpctl.task.loading import load_task
from dmpctl.task.study import (
    Study,
    apply_settings,
    parse_grid,
    parse_sweep,
    plan_trials,
    settings_grid,
    summarize,
    trial_seed,
    wilson,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
BOX = REPO_ROOT / "tasks" / "box_in_tray.yaml"


@pytest.fixture(scope="module")
def box():
    return load_task(BOX)


def test_trial_seeds_are_fixed_distinct_and_shared_by_the_settings() -> None:
    seeds = [trial_seed(7, i) for i in range(1000)]
    assert len(set(seeds)) == 1000 and all(0 <= s < 2**63 for s in seeds)
    assert seeds[:3] == [trial_seed(7, 0), trial_seed(7, 1), trial_seed(7, 2)]
    assert trial_seed(8, 0) != seeds[0]
    specs = plan_trials(3, 7, [{"speed": 1.0}, {"speed": 2.0}])
    assert [(s.setting, s.trial) for s in specs] == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    assert [s.seed for s in specs[:3]] == [s.seed for s in specs[3:]]  # the same placements under each setting


def test_the_wilson_interval_is_the_textbook_one() -> None:
    low, high = wilson(8, 10)  # (p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n), z = 1.95996
    assert low == pytest.approx(0.4902, abs=1e-4) and high == pytest.approx(0.9433, abs=1e-4)
    assert wilson(0, 5)[0] == 0.0 and wilson(5, 5)[1] == 1.0 and wilson(0, 0) == (0.0, 1.0)


def test_sweeps_are_parsed_and_checked(box) -> None:
    assert parse_sweep("speed=1,2,3", box).values == (1.0, 2.0, 3.0)
    assert parse_sweep("right.grasp.n_basis=10,30", box).key == "right.grasp.n_basis"
    for bad, message in (("speed", "expected speed="), ("speed=1,x", "expected speed="), ("speed=9", "speeds are factors"),
                         ("speed=1,1", "distinct"), ("left.nope.n_basis=10", "the left arm has no step 'nope'"),
                         ("right.grasp.n_basis=2.5", "whole numbers"), ("right.grasp.offset.w=0.01", "expected speed="),
                         ("right.grasp.offset.z=1", "at most 0.2"), ("gravity=9.8", "expected speed=")):
        with pytest.raises(UsageError, match=message):
            parse_sweep(bad, box)
    assert len(settings_grid([parse_sweep("speed=1,2", box), parse_sweep("right.grasp.offset.z=-0.01,0,0.01", box)])) == 6


def test_settings_change_a_copy_of_the_task(box) -> None:
    changed, speed = apply_settings(box, {"speed": 3.0, "right.grasp.n_basis": 12, "right.grasp.offset.z": -0.02})
    assert speed == 3.0
    step = changed.task.step("right", "grasp")
    assert step.dmp.n_basis == 12 and step.goal.offset.position[2] == -0.02
    original = box.task.step("right", "grasp")
    assert original.dmp.n_basis != 12 and original.goal.offset.position[2] != -0.02


def _fake_rows(specs):
    for spec in specs:
        success = spec.trial % 3 != 2
        yield {"trial": spec.trial, "setting": spec.setting, **spec.settings, "seed": spec.seed, "success": success,
               "refused": spec.trial == 4, "reason": "out of reach" if spec.trial == 4 else "",
               "first_failed": "" if success else "placed in the tray", "wall_s": 0.1}


def test_an_interrupted_study_keeps_its_trials_and_resumes_with_the_rest(box, tmp_path) -> None:
    out = tmp_path / "study"
    ran: list[int] = []

    def runner(specs):
        for row in _fake_rows(specs):
            ran.append(row["trial"])
            yield row

    def interrupt(row, done, total):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        Study(box, out, 6, 1, []).run(runner=runner, progress=interrupt)
    assert len((out / "trials.jsonl").read_text().splitlines()) == 3 and not (out / "summary.json").exists()
    with open(out / "trials.jsonl", "a") as journal:
        journal.write('{"trial": 5, "setting"')  # a line cut short by the interrupt
    ran.clear()
    summary = Study(box, out, 6, 1, []).run(runner=runner)
    assert ran == [3, 4, 5]  # only what was left
    assert summary["trials"] == 6 and summary["refused"] == 1 and summary["succeeded"] == 3
    assert summary["success_rate"] == pytest.approx(3 / 5) and summary["failures_by_first_check"] == {"placed in the tray": 2}
    lines = (out / "trials.csv").read_text().splitlines()
    assert lines[0].startswith("trial,setting,seed,success,refused") and len(lines) == 7
    with pytest.raises(UsageError, match="holds another study"):
        Study(box, out, 7, 1, []).run(runner=runner)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(UsageError, match="holds no dmpctl study"):
        Study(box, tmp_path / "other", 2, 1, []).run(runner=runner)
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine"


def test_the_summary_counts_per_setting() -> None:
    grid = [{"speed": 1.0}, {"speed": 2.0}]
    rows = list(_fake_rows(plan_trials(6, 0, grid)))
    summary = summarize(rows, grid)
    assert [b["settings"] for b in summary["per_setting"]] == grid
    assert all(b["trials"] == 6 and b["succeeded"] == 3 and b["refused"] == 1 for b in summary["per_setting"])


def _rows(folder: Path) -> list[list[str]]:
    """A study's trials.csv without its timing columns (what must not depend on the backend)."""
    lines = (folder / "trials.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, c in enumerate(header) if c not in ("wall_s", "cpu_s")]
    return [[line.split(",")[i] for i in keep] for line in lines]


@pytest.mark.slow
def test_the_same_rows_with_one_worker_and_two(box, tmp_path) -> None:
    one = Study(box, tmp_path / "one", 1, 5, [parse_sweep("speed=2,3", box)]).run(jobs=1)
    two = Study(box, tmp_path / "two", 1, 5, [parse_sweep("speed=2,3", box)]).run(jobs=2)
    assert one == two
    assert _rows(tmp_path / "one") == _rows(tmp_path / "two")
    assert one["trials"] == 2 and one["succeeded"] + one["refused"] <= 2
    from dmpctl.viz.study_figures import draw_study

    drawn = draw_study(box, tmp_path / "two")
    assert [p.name for p in drawn] == ["success_map.png", "success_by_setting.png", "checks.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size > 10_000 for p in drawn)


def test_the_command_line_refuses_mistakes_in_one_line(tmp_path) -> None:
    for args, message in ((["--trials", "0"], "--trials 0"), (["--vary", "gravity=1"], "--vary 'gravity=1'"),
                          (["--jobs", "-1"], "--jobs -1")):
        done = subprocess.run([sys.executable, "-m", "dmpctl.cli", "eval", str(BOX), "--out", str(tmp_path / "s"), *args],
                              capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, done.stderr
        assert done.stderr.strip().count("\n") == 0


def test_a_study_folder_has_what_it_promises(tmp_path) -> None:
    header = Study(load_task(BOX), tmp_path, 3, 2, []).header()
    assert header["format"] == "dmpctl-study" and header["trials"] == 3 and header["seed"] == 2
    json.dumps(header)


@pytest.mark.slow
def test_ray_gives_the_rows_of_the_process_pool(box, tmp_path) -> None:
    """A local Ray (two CPUs) against the process pool on the same trials (skipped without Ray:
    pip install -e '.[ray]')."""
    ray = pytest.importorskip("ray")
    from dmpctl.task.study import ray_runner

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"OPENBLAS_NUM_THREADS": "1"}})
    try:
        by_ray = Study(box, tmp_path / "ray", 2, 9, []).run(runner=ray_runner(str(BOX), "local"))
    finally:
        ray.shutdown()
    by_pool = Study(box, tmp_path / "pool", 2, 9, []).run(jobs=2)
    assert by_ray == by_pool
    assert _rows(tmp_path / "ray") == _rows(tmp_path / "pool")


def test_a_grid_places_one_object_at_the_cell_centres(box, tmp_path) -> None:
    grid = parse_grid("box:2x3", box)
    bounds = box.task.scene.objects["box"].randomize
    points = grid.points(box)
    assert len(points) == 6 and all(p[0].startswith("box=") and p[0].endswith(",0deg") for p in points)
    xs = sorted({float(p[0][4:].split(",")[0]) for p in points})
    assert xs == pytest.approx([bounds.x[0] + (bounds.x[1] - bounds.x[0]) * f for f in (0.25, 0.75)], abs=1e-4)
    ws = box.task.scene.workspace
    ys = sorted({float(p[0].split(",")[1]) for p in parse_grid("box:1x4:workspace", box).points(box)})
    assert ys == pytest.approx([ws.y[0] + (ws.y[1] - ws.y[0]) * f for f in (0.125, 0.375, 0.625, 0.875)], abs=1e-4)
    for bad, message in (("box", "expected OBJ:NXxNY"), ("cup:2x2", "no object 'cup'"), ("box:0x3", "1 to 50"),
                         ("box:2x2:moon", "expected OBJ:NXxNY"), ("box:axb", "expected OBJ:NXxNY")):
        with pytest.raises(UsageError, match=message):
            parse_grid(bad, box)
    seen = []

    def runner(specs):
        for spec in specs:
            seen.append(spec.place)
            yield from _fake_rows([spec])

    summary = Study(box, tmp_path / "grid", 99, 0, [parse_sweep("speed=2,3", box)], grid).run(runner=runner)
    assert summary["trials"] == 12 and seen == points + points  # every point under each setting; --trials is the grid's


def test_the_jitter_measure_counts_power_above_its_cut_off_only() -> None:
    from dmpctl.task.study import high_frequency_fraction

    rate = 1000.0
    t = np.arange(0, 4.0, 1 / rate)
    s = t / t[-1]
    smooth = np.stack([0.3 * (10 * s**3 - 15 * s**4 + 6 * s**5), np.zeros_like(t), np.zeros_like(t)], axis=1)
    assert high_frequency_fraction(smooth, rate, 5.0) < 1e-3
    for hz, counted in ((4.5, False), (5.5, True), (9.0, True)):
        tremor = smooth.copy()
        tremor[:, 1] += 0.0005 * np.sin(2 * np.pi * hz * t)  # half a millimetre, sideways
        fraction = high_frequency_fraction(tremor, rate, 5.0)
        # the tremor's velocity power against the whole path's: (2π f A)² / 2 over its mean square
        velocity = np.diff(tremor, axis=0) * rate
        share = (2 * np.pi * hz * 0.0005) ** 2 / 2 / (velocity - velocity.mean(axis=0)).var(axis=0).sum()
        if counted:
            assert fraction == pytest.approx(share, rel=0.05), (hz, fraction, share)
        else:
            assert fraction < 0.05 * share, (hz, fraction, share)


def test_n_basis_for_every_step(box) -> None:
    assert parse_sweep("n_basis=10,40", box).values == (10.0, 40.0)
    with pytest.raises(UsageError, match="whole numbers"):
        parse_sweep("n_basis=1", box)
    changed, _ = apply_settings(box, {"n_basis": 17})
    assert {s.dmp.n_basis for arm in ("left", "right") for s in changed.task.steps(arm)} == {17}


def test_wider_kernels_give_a_smoother_primitive_and_are_saved_with_it(tmp_path) -> None:
    from dmpctl.dmp import DMP
    from dmpctl.dmp.io import load, save
    from dmpctl.task.study import high_frequency_fraction

    t = np.linspace(0.0, 10.0, 10_001)
    s = t / t[-1]
    path = np.stack([0.3 * (10 * s**3 - 15 * s**4 + 6 * s**5) + 0.002 * np.sin(2 * np.pi * 3.0 * t), 0.1 * s], axis=1)
    jitter = {}
    for scale in (0.5, 1.0, 2.0):
        dmp = DMP.fit(t, path, n_basis=60, width_scale=scale)
        jitter[scale] = high_frequency_fraction(dmp.rollout(dt=0.001).y, 1000.0, 2.0)
        save(dmp, tmp_path / f"w{scale}.npz")
        back = load(tmp_path / f"w{scale}.npz")
        assert back.width_scale == scale and np.array_equal(back.widths, dmp.widths)
        assert np.array_equal(back.rollout(dt=0.001).y, dmp.rollout(dt=0.001).y)
    assert jitter[2.0] < jitter[1.0] < jitter[0.5], jitter  # 60 kernels over 10 s follow a 3 Hz wiggle less when wider
    params, _ = DMP.fit(t, path, n_basis=60).to_arrays()
    assert "width_scale" not in params  # files of the default width are written as before


def test_kernel_width_is_a_setting_that_relearns(box) -> None:
    from dmpctl.task.learning import dmp_settings

    assert parse_sweep("kernel_width=0.5,2", box).values == (0.5, 2.0)
    with pytest.raises(UsageError, match="factors from 0.25 to 4"):
        parse_sweep("kernel_width=8", box)
    changed, _ = apply_settings(box, {"kernel_width": 2.0})
    step = changed.task.step("right", "grasp")
    assert dmp_settings(step)["kernel_width"] == 2.0
    assert "kernel_width" not in dmp_settings(box.task.step("right", "grasp"))  # the default: primitives stay current


def test_the_figures_of_a_study_whose_first_trial_was_refused(box, tmp_path) -> None:
    """A refused trial has no checks: the figures take the limits from a trial that ran (the
    first trial refused made it crash), and the timings are the CSV's last columns."""
    from dmpctl.viz.study_figures import draw_study

    def runner(specs):
        for spec in specs:
            row = {"trial": spec.trial, "setting": spec.setting, **spec.settings, "seed": spec.seed, "refused": spec.trial == 0,
                   "success": spec.trial != 0, "reason": "placement refused: out of reach" if spec.trial == 0 else "", "first_failed": "",
                   "box.x": 0.5 + 0.01 * spec.trial, "box.y": 0.0, "box.yaw_deg": 0.0}
            if spec.trial:
                row.update({"check:placed": True, "figure:placed:position": 0.002 * spec.trial, "figure:placed:position_max": 0.03,
                            "simulated_s": 20.0})
            row.update(wall_s=1.0, cpu_s=1.0)
            yield row

    Study(box, tmp_path / "s", 4, 0, [parse_sweep("speed=2,3", box)]).run(runner=runner)
    drawn = draw_study(box, tmp_path / "s")
    assert [p.name for p in drawn] == ["success_map.png", "success_by_setting.png", "checks.png"]
    header = (tmp_path / "s" / "trials.csv").read_text().splitlines()[0].split(",")
    assert header[-3:] == ["simulated_s", "wall_s", "cpu_s"]
