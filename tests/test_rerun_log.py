"""dmpctl.viz.rerun_log: a logger without a sink does nothing; with --rrd the file written from the
real scene, read back with rr.chunk.RrdReader, holds the scene's entities, the whole run on the
sim_time timeline, the values the controller measured, the events and a blueprint."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest

from dmpctl.errors import DmpctlError
from dmpctl.viz.rerun_log import RerunLogger
from dmpctl.viz.rerun_scene import xyzw

mujoco = pytest.importorskip("mujoco")
rr = pytest.importorskip("rerun")


def test_default_logger_does_nothing_and_imports_nothing() -> None:
    code = (
        "import sys; from dmpctl.viz.rerun_log import RerunLogger; "
        "lg = RerunLogger.open(); assert not lg.enabled; "
        "lg.log_model(None); lg.tick(None); lg.step_started('left', 's', 0.0); lg.log_dmp('left', 0, [0], [1], [[0, 0, 0]]); "
        "lg.step_finished('left', 's', 1.0); lg.event(1.0, 'x'); assert lg.close('done') is None; "
        "print([m for m in ('rerun', 'mujoco') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_one_sink_at_a_time_and_rrd_suffix(tmp_path: Path) -> None:
    with pytest.raises(DmpctlError, match="--rerun and --rrd"):
        RerunLogger.open(spawn=True, save=tmp_path / "a.rrd")
    with pytest.raises(DmpctlError, match=r"\.rrd"):
        RerunLogger.open(save=tmp_path / "a.txt")


def test_tick_before_log_model_is_a_bug(tmp_path: Path) -> None:
    from dmpctl.sim import Simulation

    logger = RerunLogger.open(save=tmp_path / "a.rrd")
    with pytest.raises(RuntimeError, match="log_model"):
        logger.tick(Simulation.load())
    logger.close()


def test_geoms_map_to_rerun_primitives_in_the_geom_frame() -> None:
    from dmpctl.viz.rerun_scene import geom_shape

    model = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
        <geom name="floor" type="plane" size="0 0 1"/>
        <body name="b"><freejoint/>
          <geom name="cap" type="capsule" size="0.02 0.1"/><geom name="cyl" type="cylinder" size="0.03 0.05"/>
          <geom name="box" type="box" size="0.1 0.2 0.3"/><geom name="ball" type="sphere" size="0.04"/>
          <geom name="egg" type="ellipsoid" size="0.01 0.02 0.03"/>
        </body></worldbody></mujoco>""")
    shapes = {model.geom(g).name: geom_shape(model, g) for g in range(model.ngeom)}
    kind, fields = shapes["cap"]  # centred in MuJoCo, from the origin along +z in Rerun
    assert kind == "Capsules3D" and fields["lengths"] == [pytest.approx(0.2)] and fields["radii"] == [pytest.approx(0.02)]
    assert fields["translations"] == [[0.0, 0.0, pytest.approx(-0.1)]]
    assert shapes["cyl"][0] == "Cylinders3D" and shapes["cyl"][1]["lengths"] == [pytest.approx(0.1)]
    np.testing.assert_allclose(shapes["box"][1]["half_sizes"][0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(shapes["ball"][1]["half_sizes"][0], [0.04] * 3)
    np.testing.assert_allclose(shapes["egg"][1]["half_sizes"][0], [0.01, 0.02, 0.03])
    assert shapes["floor"][0] == "Boxes3D"
    np.testing.assert_allclose(xyzw(np.array([1.0, 2, 3, 4])), [2, 3, 4, 1])


def test_finger_series_follow_the_robot_contract() -> None:
    from dmpctl.robot.contract import HAND_JOINTS
    from dmpctl.viz.rerun_series import FINGER_COLUMNS

    assert list(HAND_JOINTS) == FINGER_COLUMNS


def read_rrd(path: Path) -> dict[str, list]:
    chunks: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        chunks.setdefault(chunk.entity_path, []).append(chunk)
    return chunks


def times_of(chunks: list) -> np.ndarray:
    import pyarrow as pa

    out = []
    for chunk in chunks:
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        out.append(batch.column(batch.schema.names.index("sim_time")).cast(pa.int64()).to_numpy() / 1e9)
    return np.sort(np.concatenate(out))


def scalars_of(chunks: list, width: int) -> tuple[np.ndarray, np.ndarray]:
    import pyarrow as pa

    times, values = [], []
    for chunk in chunks:
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        times.append(batch.column(batch.schema.names.index("sim_time")).cast(pa.int64()).to_numpy() / 1e9)
        column = batch.column(next(n for n in batch.schema.names if n.endswith("scalars")))
        values.append(column.flatten().to_numpy().reshape(-1, width))
    t, v = np.concatenate(times), np.concatenate(values)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory: pytest.TempPathFactory):
    """1.2 s of the real scene, both arms moving in two steps, logged to an .rrd at 1 kHz series."""
    from dmpctl.sim import ExecuteReference, Reference, Simulation, minimum_jerk

    path = tmp_path_factory.mktemp("rerun") / "run.rrd"
    sim = Simulation.load()
    logger = RerunLogger.open(save=path, series_rate_hz=1000.0, scene_rate_hz=50.0, buffer_seconds=0.5)
    logger.log_model(sim.model, sim.data)
    logger.log_demonstration("left", "reach", np.array([[0.4, 0.3, 1.0], [0.45, 0.3, 0.95], [0.5, 0.25, 0.9]]))
    results: list[Future] = []
    start_time = sim.time
    n = 600
    for k, step in enumerate(("reach", "back")):
        for side, sign in (("left", 1.0), ("right", -1.0)):
            p, q = sim.tcp_pose(side)
            s, _ = minimum_jerk(np.linspace(0.0, 1.0, n))
            target = p + s[:, None] * np.array([0.04, 0.02 * sign, -0.03]) * (1 if k == 0 else -1)
            future: Future = Future()
            results.append(future)
            sim.submit(ExecuteReference(side, Reference(target, np.tile(q, (n, 1))), record=True, result=future))
            logger.step_started(side, step, sim.time, goal=(target[-1], q), frame=("board", np.zeros(3), np.array([1.0, 0, 0, 0])))
            phase = np.exp(-np.log(100) * np.arange(n) / (n - 1))
            logger.log_dmp(side, sim.time, np.arange(n) * 1e-3, phase, np.zeros((n, 3)))
        for _ in range(n):
            sim.step()
            logger.tick(sim)
        for side in ("left", "right"):
            logger.step_finished(side, step, sim.time)
    assert not path.exists()  # written under a temporary name until closed
    assert logger.close("outcome: success") == path
    end_time = sim.time
    # the first step's recordings end when the second step's references replace them
    return path, sim, [f.result(timeout=0) for f in results[:2]], start_time, end_time, logger


def test_rrd_holds_the_scene_series_paths_events_and_blueprint(logged_run) -> None:
    path, sim, _, _, _, logger = logged_run
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary file left
    chunks = read_rrd(path)
    model = sim.model
    moving = [model.body(b).name for b in range(model.nbody) if model.body_weldid[b] != 0]
    assert len(moving) > 40
    for name in moving:
        assert f"/world/bodies/{name}" in chunks
    capsule = next(g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE and model.geom_group[g] == 2)
    geom_path = f"/world/bodies/{model.body(model.geom_bodyid[capsule]).name}/{model.geom(capsule).name or f'geom_{capsule}'}"
    assert all(c.is_static for c in chunks[geom_path])
    for side in ("left", "right"):
        for entity in ("position/actual", "position/commanded", "orientation/actual", "tracking_error", "fingers/actual",
                       "fingers/target", "contact_force", "dmp/phase", "dmp/forcing"):
            assert f"/arms/{side}/{entity}" in chunks, entity
        assert f"/world/paths/{side}/executed" in chunks and f"/world/goals/{side}" in chunks
    for entity in ("/task/cut_depth", "/task/blade_force", "/events", "/world/paths/left/demonstrated/reach", "/world/frames/board"):
        assert entity in chunks
    events = sum(c.num_rows for c in chunks["/events"] if not c.is_static)
    assert events == 2 * 2 * 2 + 1  # starts and ends of 2 steps of 2 arms, the outcome
    assert rr.chunk.RrdReader(path).blueprints()
    # a file is not sent step by step: two full buffers of 0.5 s flushed by themselves, then close
    assert logger.counts["flushes"] == 3


def test_rrd_covers_the_whole_run_with_the_measured_values(logged_run) -> None:
    import pyarrow as pa

    path, sim, recordings, start_time, end_time, _ = logged_run
    chunks = read_rrd(path)
    t, actual = scalars_of(chunks["/arms/left/position/actual"], 3)
    ticks = round((end_time - start_time) / 1e-3)
    np.testing.assert_allclose(t, start_time + np.arange(ticks) * 1e-3, atol=1e-9)  # every tick, first to last
    # what the simulator itself recorded for the left arm's first step, at the same times
    first = recordings[0]
    at = np.searchsorted(t, first.time - 1e-9)
    np.testing.assert_allclose(t[at], first.time, atol=1e-9)
    np.testing.assert_allclose(actual[at], first.tcp_position, atol=1e-12)
    # the executed path, updated at every step's end, holds every sample of the run at its end
    path_t, strips = [], []
    for chunk in chunks["/world/paths/left/executed"]:
        batch = chunk.to_record_batch()
        path_t += (batch.column(batch.schema.names.index("sim_time")).cast(pa.int64()).to_numpy() / 1e9).tolist()
        strips += batch.column(batch.schema.names.index("LineStrips3D:strips")).to_pylist()
    assert len(path_t) == 3  # the left arm's two step ends, then close
    final = np.array(strips[int(np.argmax(path_t))][0])
    np.testing.assert_allclose(final, actual.astype(np.float32), atol=1e-7)
    scene_t = times_of(chunks["/world/bodies/left_link7"])
    assert scene_t[0] == pytest.approx(start_time, abs=1e-9) and scene_t[-1] == pytest.approx(end_time - 1e-3, abs=1e-9)
    error_t, error = scalars_of(chunks["/arms/right/tracking_error"], 2)
    assert len(error_t) == ticks and np.all(np.isfinite(error)) and error[:, 0].max() < 50.0  # mm
    phase_t, phase = scalars_of(chunks["/arms/right/dmp/phase"], 1)
    assert phase[0, 0] == pytest.approx(1.0) and phase_t[0] == pytest.approx(start_time)


def test_connect_refuses_a_url_nothing_listens_at() -> None:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # free, and closed again below: nothing listens there
    with pytest.raises(DmpctlError, match="no Rerun viewer listens"):
        RerunLogger.open(connect=f"rerun+http://127.0.0.1:{port}/proxy")
    with pytest.raises(DmpctlError, match="expected a Rerun gRPC URL"):
        RerunLogger.open(connect="localhost:9876")


def test_connect_streams_to_a_grpc_server() -> None:
    import socket

    from dmpctl.sim import Simulation

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = rr.RecordingStream("dmpctl_test_server")  # kept alive: its gRPC server lives with it
    url = server.serve_grpc(grpc_port=port)
    sim = Simulation.load()
    logger = RerunLogger.open(connect=url)
    assert logger.enabled and logger.sink == "connect"
    logger.log_model(sim.model, sim.data)
    for _ in range(50):
        sim.step()
        logger.tick(sim)
    logger.step_finished("left", "reach", sim.time)
    assert logger.counts["flushes"] == 1  # a live viewer gets every step at its end
    assert logger.close("outcome: success") is None
    assert logger.counts["series_samples"] == len(range(0, 50, logger.series_stride)) + 1  # + the last tick
    server.disconnect()


def test_dmp_terms_are_the_rollouts_phase_and_forcing() -> None:
    from types import SimpleNamespace

    from dmpctl.dmp import PoseDMP
    from dmpctl.viz.rerun_series import dmp_terms

    t = np.linspace(0.0, 2.0, 2001)
    s = (t / 2.0)[:, None]
    demo = np.concatenate((0.1 * np.sin(np.pi * s) + s * [0.2, -0.1, 0.05], np.tile([1.0, 0, 0, 0], (len(t), 1)),
                           s * np.linspace(0.1, 0.5, 15)), axis=1)
    primitive = PoseDMP.fit(t, demo, n_basis=20, scale_forcing=True)
    start, goal = demo[0].copy(), demo[-1].copy()
    start[:3] += [0.05, 0.02, 0.0]
    goal[:3] += [0.1, -0.05, 0.03]
    duration = 1.0  # twice as fast
    rollout = primitive.rollout(dt=1e-3, duration=duration, start=start, goal=goal)
    motion = SimpleNamespace(t=rollout.t, position=rollout.y[:, :3], fingers=rollout.y[:, 7:],
                             goal=SimpleNamespace(position=goal[:3]), goal_fingers=goal[7:])
    times, phase, forcing = dmp_terms(primitive, motion)
    np.testing.assert_array_equal(times, rollout.t)
    assert phase[0] == 1.0 and phase[-1] == pytest.approx(0.01)
    # the transformation system: tau^2 ydd = alpha_z (beta_z (g - y) - tau yd) + f
    dmp = primitive.position
    y, yd, ydd = rollout.y[:, :3], rollout.yd[:, :3], rollout.ydd[:, :3]
    expected = duration**2 * ydd - dmp.alpha_z * (dmp.beta_z * (goal[:3] - y) - duration * yd)
    np.testing.assert_allclose(forcing, expected, atol=1e-6 * np.abs(expected).max())
    assert np.abs(forcing).max() > 0.1  # a real forcing term, not zeros
    # at the series rate: the same values at every 10th sample, computed for those alone
    t10, phase10, forcing10 = dmp_terms(primitive, motion, stride=10)
    np.testing.assert_array_equal(t10, times[::10])
    np.testing.assert_allclose(phase10, phase[::10], rtol=1e-15)
    np.testing.assert_allclose(forcing10, forcing[::10], rtol=1e-12, atol=1e-15)
