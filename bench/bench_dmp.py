"""Benchmark: dmpctl's DMPs against movement_primitives (DFKI, 0.9.1) on the same data, one run.

    python bench/bench_dmp.py            # about a minute on 2 shared cores
    python bench/bench_dmp.py --quick    # fewer repeats

Prints one table: fit time, rollout time, reproduction RMSE, final-goal error, and ratios
(movement_primitives / ours; > 1 means ours is faster or more accurate). Times are medians
of repeated runs after one warm-up run ("cold" = first fit in a fresh grid cache).
RMSE of a synthetic demo is measured against its noise-free path; on the real data against
the demonstration itself. Needs the bench extras: ``pip install -e '.[bench]'``.
"""

from __future__ import annotations

import os

# One BLAS thread for both libraries: on a shared 2-core machine OpenBLAS threads that wait for
# a busy core make every small matrix product 3-10x slower and the timings meaningless.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dmpctl.dmp import DMP, DemonstrationWarning, PoseDMP, QuaternionDMP, find_jumps  # noqa: E402
from dmpctl.dmp import discrete as _discrete  # noqa: E402
from dmpctl.maths import quat_angle, quat_exp, quat_multiply  # noqa: E402

try:
    from movement_primitives.dmp import DMP as MpDMP
    from movement_primitives.dmp import CartesianDMP as MpCartesianDMP
except ImportError:  # pragma: no cover - the bench needs its extras
    sys.exit("movement_primitives is not installed: pip install -e '.[bench]'")

DATASET = REPO.parent / "shared" / "datasets" / "kinesthetic-3d"


def timed(fn, repeats: int) -> tuple[float, object]:
    """Median wall time (s) of ``repeats`` calls after one warm-up call, and the last result."""
    result = fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), result


def cold(fn) -> float:
    """Time of one call with the fit's grid-response cache cleared."""
    _discrete._grid_response.cache_clear()
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def at(t_out: np.ndarray, y_out: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``y_out`` sampled at the times ``t`` (linear interpolation per dimension)."""
    return np.stack([np.interp(t, t_out, y_out[:, d]) for d in range(y_out.shape[1])], axis=1)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def synthetic(n_dims: int, seed: int = 0, duration: float = 10.0, rate: float = 1000.0):
    """Minimum-jerk reaches with a lateral bump, as in the peers' guide."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, duration, int(round(duration * rate)) + 1)
    s = t / duration
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    bump = np.exp(-(((s - 0.5) / 0.1) ** 2))
    if n_dims == 3:
        Y = np.c_[0.3 * mj, 0.2 * mj + 0.05 * bump, -0.1 * mj] + np.array([0.4, -0.2, 0.5])
    else:
        Y = rng.normal(0, 0.2, n_dims) * mj[:, None] + rng.normal(0, 0.05, n_dims) * bump[:, None] + rng.normal(0, 0.3, n_dims)
    return t, Y


def row(table, case, who, fit_s, roll_s, err, goal_err, unit="m"):
    table.append((case, who, fit_s * 1e3, roll_s * 1e3, err, goal_err, unit))


def bench_positions(table, ratios, repeats):
    t, clean = synthetic(3)
    noisy = clean + np.random.default_rng(1).normal(0, 1e-4, clean.shape)
    for label, demo in (("(a) 3-D clean", clean), ("(a) 3-D noisy 0.1 mm", noisy)):
        results = {}
        for method in ("rollout", "lwr"):
            fit_s, ours = timed(lambda: DMP.fit(t, demo, 50, method=method), repeats)
            roll_s, traj = timed(lambda: ours.rollout(dt=0.001), repeats)
            err = rmse(at(traj.t, traj.y, t), clean)
            row(table, label, f"dmpctl DMP ({method})", fit_s, roll_s, err, np.linalg.norm(traj.y[-1] - clean[-1]))
            results[method] = (fit_s, roll_s, err)
        mp = MpDMP(n_dims=3, execution_time=10.0, dt=0.001, n_weights_per_dim=50)
        fit_s, _ = timed(lambda: mp.imitate(t, demo), repeats)
        roll_s, (t_mp, y_mp) = timed(lambda: mp.open_loop(), max(1, repeats // 2))
        err = rmse(at(t_mp, y_mp, t), clean)
        row(table, label, "movement_primitives DMP", fit_s, roll_s, err, np.linalg.norm(y_mp[-1] - clean[-1]))
        f, r, e = results["rollout"]
        ratios.append((label, fit_s / f, roll_s / r, err / e))


def bench_workload(table, ratios, repeats):
    t, Y = synthetic(22, seed=2)
    Y = Y + np.random.default_rng(3).normal(0, 1e-4, Y.shape)
    clean = synthetic(22, seed=2)[1]
    label = "(b) 22-D, 50 kernels"
    cold_s = cold(lambda: DMP.fit(t, Y, 50))
    fit_s, ours = timed(lambda: DMP.fit(t, Y, 50), repeats)
    roll_s, traj = timed(lambda: ours.rollout(dt=0.001), repeats)
    err = rmse(at(traj.t, traj.y, t), clean)
    row(table, label, "dmpctl DMP", fit_s, roll_s, err, np.linalg.norm(traj.y[-1] - clean[-1]))
    row(table, label, "  (first fit, cold cache)", cold_s, float("nan"), float("nan"), float("nan"))
    ours.reset()
    step_s, _ = timed(lambda: ours.step(0.001), 2000)
    # The same workload as the paper's per-arm primitive: 3 positions, a quaternion, 15 joints.
    s = t / t[-1]
    quats = quat_exp(np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, (0.8, -0.3, 0.5)))
    pose = np.hstack((Y[:, :3], quats, Y[:, 3:18]))
    pose_fit, arm = timed(lambda: PoseDMP.fit(t, pose, 50), repeats)
    pose_roll, _ = timed(lambda: arm.rollout(dt=0.001), repeats)
    row(table, label, "dmpctl PoseDMP (3 + quaternion + 15)", pose_fit, pose_roll, float("nan"), float("nan"))
    mp = MpDMP(n_dims=22, execution_time=10.0, dt=0.001, n_weights_per_dim=50)
    mp_fit, _ = timed(lambda: mp.imitate(t, Y), repeats)
    mp_roll, (t_mp, y_mp) = timed(lambda: mp.open_loop(), max(1, repeats // 2))
    mp_err = rmse(at(t_mp, y_mp, t), clean)
    row(table, label, "movement_primitives DMP", mp_fit, mp_roll, mp_err, np.linalg.norm(y_mp[-1] - clean[-1]))
    ratios.append((label, mp_fit / fit_s, mp_roll / roll_s, mp_err / err))
    ratios.append(("(b) cold first fit", mp_fit / cold_s, float("nan"), float("nan")))
    return step_s


def bench_orientation(table, ratios, repeats):
    t = np.linspace(0.0, 10.0, 10001)
    s = t / 10.0
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    rotvec = np.c_[1.2 * mj, 0.3 * np.sin(np.pi * s) ** 2, -0.8 * mj]
    q_clean = quat_multiply(quat_exp(rotvec), quat_exp(np.array([0.3, -0.2, 0.1])))
    rng = np.random.default_rng(4)
    q_noisy = quat_multiply(quat_exp(rng.normal(0, 1e-4, (len(t), 3))), q_clean)
    label = "orientation, noisy 1e-4 rad"
    errors = {}
    for mode in ("so3", "components"):
        fit_s, ours = timed(lambda: QuaternionDMP.fit(t, q_noisy, 50, mode=mode), repeats)
        roll_s, traj = timed(lambda: ours.rollout(dt=0.001), repeats)
        err = float(np.sqrt(np.mean(quat_angle(traj.q[: len(t)], q_clean) ** 2)))
        row(table, label, f"dmpctl QuaternionDMP ({mode})", fit_s, roll_s, err, float(quat_angle(traj.q[-1], q_clean[-1])), "rad")
        errors[mode] = (fit_s, roll_s, err)
    positions = synthetic(3)[1]
    cart = MpCartesianDMP(execution_time=10.0, dt=0.001, n_weights_per_dim=50)
    pq = np.hstack((positions, q_noisy))
    fit_s, _ = timed(lambda: cart.imitate(t, pq), max(1, repeats // 2))
    roll_s, (t_mp, y_mp) = timed(lambda: cart.open_loop(quaternion_step_function="cython"), max(1, repeats // 2))
    q_mp = y_mp[: len(t), 3:]
    err = float(np.sqrt(np.mean(quat_angle(q_mp, q_clean[: len(q_mp)]) ** 2)))
    row(table, label, "movement_primitives CartesianDMP (pos+quat)", fit_s, roll_s, err, float(quat_angle(y_mp[-1, 3:], q_clean[-1])), "rad")
    f, r, e = errors["so3"]
    ratios.append((label + " (so3)", fit_s / f, roll_s / r, err / e))


def compare_on(t, Y, allow_jumps):
    """Fit ours and movement_primitives on one demo; times, RMSE and goal error vs the demo."""
    dt = float(np.mean(np.diff(t)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DemonstrationWarning)
        fit_s, ours = timed(lambda: DMP.fit(t, Y, 50, allow_jumps=allow_jumps), 3)
    roll_s, traj = timed(lambda: ours.rollout(dt=dt), 3)
    mp = MpDMP(n_dims=3, execution_time=float(t[-1]), dt=dt, n_weights_per_dim=50)
    mp_fit, _ = timed(lambda: mp.imitate(t, Y), 3)
    mp_roll, (t_mp, y_mp) = timed(lambda: mp.open_loop(), 3)
    return (
        fit_s, roll_s, rmse(at(traj.t, traj.y, t), Y), np.linalg.norm(traj.y[-1] - Y[-1]),
        mp_fit, mp_roll, rmse(at(t_mp, y_mp, t), Y), np.linalg.norm(y_mp[-1] - Y[-1]),
    )


def bench_dataset(per_demo):
    files = sorted(DATASET.glob("*/*.csv"))
    if not files:
        print(f"(c) skipped: no dataset at {DATASET}")
        return
    for path in files:
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        t, Y = data[:, 0], data[:, 1:4]
        name = f"{path.parent.name}/{path.stem}"
        jumps = find_jumps(t, Y, 0.5)
        try:
            DMP.fit(t, Y, 50)
            reported = "none"
        except ValueError as exc:
            reported = ",".join(str(k) for k in np.unique(jumps[:, 0])) if "allow_jumps" in str(exc) else f"error: {exc}"
        raw = compare_on(t, Y, allow_jumps=True)
        k = int(jumps[:, 0].max()) + 1 if len(jumps) else 0  # the clean part after the last jump
        clean = compare_on(t[k:] - t[k], Y[k:], allow_jumps=False)
        per_demo.append((name, len(t), reported, raw, clean))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    args = parser.parse_args()
    repeats = 3 if args.quick else 7
    table: list = []
    ratios: list = []
    per_demo: list = []
    bench_positions(table, ratios, repeats)
    step_s = bench_workload(table, ratios, repeats)
    bench_orientation(table, ratios, repeats)
    bench_dataset(per_demo)

    print(f"{'case':<30} {'implementation':<44} {'fit ms':>9} {'rollout ms':>11} {'RMSE':>10} {'goal err':>10}")
    for case, who, fit_ms, roll_ms, err, goal_err, unit in table:
        print(f"{case:<30} {who:<44} {fit_ms:9.2f} {roll_ms:11.2f} {err:10.2e} {goal_err:10.2e} {unit}")
    print(f"\ndmpctl DMP.step (22-D): {step_s * 1e6:.1f} us per call")
    print(f"\n{'ratios movement_primitives / dmpctl':<44} {'fit':>8} {'rollout':>8} {'RMSE':>8}")
    for case, fit_r, roll_r, err_r in ratios:
        print(f"{case:<44} {fit_r:8.1f} {roll_r:8.1f} {err_r:8.1f}")
    found = {r[0]: r for r in ratios}
    noisy = next(e for c, w, f, r, e, g, u in table if c.startswith("(a) 3-D noisy") and "(rollout)" in w)
    orient = next(e for c, w, f, r, e, g, u in table if c.startswith("orientation") and "(so3)" in w)
    workload = found["(b) 22-D, 50 kernels"]
    print("\nissue 2 targets:")
    print(f"  (b) fit >= 10x faster than movement_primitives: {workload[1]:.1f}x {'met' if workload[1] >= 10 else 'MISSED'}")
    print(f"  (b) rollout >= 20x faster: {workload[2]:.1f}x {'met' if workload[2] >= 20 else 'MISSED'}")
    print(f"  (a) RMSE on the noisy demo <= 2e-4 m: {noisy:.2e} {'met' if noisy <= 2e-4 else 'MISSED'}")
    print(f"  orientation RMSE on the noisy demo <= 3e-4 rad: {orient:.2e} {'met' if orient <= 3e-4 else 'MISSED'}")
    if per_demo:
        print("\n(c) real demonstrations, 50 kernels; RMSE and goal error vs the demo (m). 'raw': the whole")
        print("    recording, fitted with allow_jumps=True (every file has a jump); 'clean': the part after the last jump.")
        print(f"{'demo':<22} {'n':>4} {'jump after':>10} | {'raw: ours':>10} {'mp':>9} {'mp/ours':>7} | {'clean: ours':>11} {'mp':>9} {'mp/ours':>7} {'goal ours':>9} {'goal mp':>9}")
        worse_raw = worse_clean = 0
        for name, n, reported, raw, clean in per_demo:
            worse_raw += raw[2] > raw[6]
            worse_clean += clean[2] > clean[6]
            print(
                f"{name:<22} {n:4d} {reported:>10} | {raw[2]:10.2e} {raw[6]:9.2e} {raw[6] / raw[2]:7.2f} | "
                f"{clean[2]:11.2e} {clean[6]:9.2e} {clean[6] / clean[2]:7.2f} {clean[3]:9.1e} {clean[7]:9.1e}"
            )
        for label, index in (("raw", 3), ("clean", 4)):
            parts = [d[index] for d in per_demo]
            ratio = np.array([p[6] / p[2] for p in parts])
            print(
                f"(c) {label}: {len(parts)} demos, ours worse than movement_primitives on "
                f"{worse_raw if label == 'raw' else worse_clean}; RMSE ratio mp/ours min {ratio.min():.2f} median {np.median(ratio):.2f}; "
                f"median fit {np.median([p[0] for p in parts]) * 1e3:.2f} ms (mp {np.median([p[4] for p in parts]) * 1e3:.2f}), "
                f"rollout {np.median([p[1] for p in parts]) * 1e3:.2f} ms (mp {np.median([p[5] for p in parts]) * 1e3:.2f})"
            )

if __name__ == "__main__":
    main()
