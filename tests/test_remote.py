"""dmpctl serve: the wire protocol (pure), the 1 kHz server and the client over loopback.

The server runs in a thread of the test process, paced to the wall clock, on a free port; the
tests send commands through the client (and raw packets where a client would never send them)."""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from dmpctl.remote import protocol
from dmpctl.remote.client import Client, CommandRefused, ServerUnreachable, parse_url
from dmpctl.remote.protocol import COMMANDS, ProtocolError

REPO_ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------------------------
# The protocol, without sockets


def test_a_body_with_arrays_round_trips_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    args = {"side": "left", "goal": rng.normal(size=22), "primitive": {"arrays": {"w": rng.normal(size=(50, 22))}, "n": 3},
            "list": [1, 2.5, None, {"x": np.arange(3.0)}]}
    back = protocol.decode_body(protocol.encode_body(args))
    assert back["side"] == "left" and back["primitive"]["n"] == 3 and back["list"][:3] == [1, 2.5, None]
    assert back["goal"].tobytes() == args["goal"].tobytes()
    assert back["primitive"]["arrays"]["w"].tobytes() == args["primitive"]["arrays"]["w"].tobytes()
    assert back["list"][3]["x"].tolist() == [0.0, 1.0, 2.0]


def test_a_message_is_split_into_packets_and_reassembled_in_any_order() -> None:
    body = protocol.encode_body({"w": np.arange(2000.0)})  # 16 kB: 14 packets
    packets = protocol.encode_message(COMMANDS["execute"], 7, 3, 123, body)
    assert len(packets) == -(-len(body) // protocol.MAX_PAYLOAD) and all(len(p) <= protocol.HEADER_SIZE + protocol.MAX_PAYLOAD for p in packets)
    random.Random(1).shuffle(packets)
    assembler = protocol.Reassembler()
    results = [assembler.add(*protocol.parse_packet(p), now=0.0) for p in packets]
    assert all(r is None for r in results[:-1])
    header, whole = results[-1]
    assert whole == body and header.sequence == 3 and header.session == 7
    assert protocol.decode_body(whole)["w"].tolist() == list(np.arange(2000.0))


def _valid(body: bytes = b"\x02\x00\x00\x00{}", secret: bytes | None = None) -> bytes:
    return protocol.encode_message(COMMANDS["status"], 1, 1, 0, body, secret)[0]


def _recrc(packet: bytes) -> bytes:
    """The packet with its checksum made right again (to reach the checks after it)."""
    head = packet[:protocol.HEADER_SIZE - 4] + b"\0\0\0\0"
    n = struct.unpack_from("<H", packet, 34)[0]
    crc = zlib.crc32(packet[protocol.HEADER_SIZE:protocol.HEADER_SIZE + n], zlib.crc32(head))
    return packet[:protocol.HEADER_SIZE - 4] + struct.pack("<I", crc) + packet[protocol.HEADER_SIZE:]


@pytest.mark.parametrize(("damage", "reason"), [
    (lambda p: p[:10], "short"),
    (lambda p: b"XMPC" + p[4:], "magic"),
    (lambda p: p[:4] + b"\x02" + p[5:], "version"),
    (lambda p: p[:-1], "length"),  # the payload is one byte shorter than its header says
    (lambda p: _recrc(p[:24] + struct.pack("<I", 10**7) + p[28:]), "length"),  # a message length beyond the limit
    (lambda p: _recrc(p[:30] + struct.pack("<H", 5) + p[32:]), "length"),  # packet index beyond the count
    (lambda p: p[:-1] + bytes([p[-1] ^ 1]), "checksum"),  # one bit of the payload
    (lambda p: p[:12] + bytes([p[12] ^ 0x80]) + p[13:], "checksum"),  # one bit of the sequence number
])
def test_every_damaged_packet_is_refused_with_its_reason(damage, reason) -> None:
    protocol.parse_packet(_valid())  # the undamaged one passes
    with pytest.raises(ProtocolError) as error:
        protocol.parse_packet(damage(_valid()))
    assert error.value.reason == reason


def test_an_authenticated_server_refuses_packets_without_the_right_tag() -> None:
    secret = b"0123456789abcdef0123"
    protocol.parse_packet(_valid(secret=secret), secret)
    for packet in (_valid(), _valid(secret=b"another secret of 20b")):
        with pytest.raises(ProtocolError) as error:
            protocol.parse_packet(packet, secret)
        assert error.value.reason == "unauthenticated"


def test_malformed_bodies_are_protocol_errors() -> None:
    good = protocol.encode_body({"a": np.zeros(2)})
    for body in (b"", b"\xff\xff\xff\xff{}", b"\x02\x00\x00\x00[]", good[:-1], good + b"x",
                 protocol.encode_body({"a": {"$array": 1, "shape": [2]}}), b"\x05\x00\x00\x00{\"a\":"):
        with pytest.raises(ProtocolError):
            protocol.decode_body(body)


def test_the_reassembler_is_bounded_and_forgets_incomplete_messages() -> None:
    assembler = protocol.Reassembler(max_pending=3, timeout=1.0)
    body = b"\0" * 3000  # three packets each
    for sequence in range(5):
        first = protocol.encode_message(1, 9, sequence, 0, body)[0]
        assert assembler.add(*protocol.parse_packet(first), now=0.0) is None
    assert assembler.pending == 3 and assembler.dropped["evicted"] == 2
    assembler.expire(now=1.5)
    assert assembler.pending == 0 and assembler.dropped["incomplete"] == 3


def test_urls() -> None:
    assert parse_url("udp://127.0.0.1:47707") == ("127.0.0.1", 47707)
    for bad in ("tcp://127.0.0.1:1", "udp://127.0.0.1", "127.0.0.1:5", "udp://:5", "udp://h:99999"):
        with pytest.raises(Exception, match="udp://HOST:PORT"):
            parse_url(bad)


# --------------------------------------------------------------------------------------------
# The server over loopback

pytest.importorskip("mujoco")


class Running:
    def __init__(self, **config) -> None:
        from dmpctl.remote.server import Server, ServerConfig
        from dmpctl.sim import Simulation

        self.sim = Simulation.load()
        self.server = Server(self.sim, ServerConfig(port=0, **config))
        self.url = f"udp://127.0.0.1:{self.server.address[1]}"
        self.result: dict = {}
        self.thread = threading.Thread(target=lambda: self.result.update(counters=self.server.serve()), daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.stop()
        self.thread.join(timeout=10)


@pytest.fixture(scope="module")
def served():
    running = Running(stream_timeout=0.2)
    yield running
    running.close()


@pytest.fixture
def robot(served):
    with Client(served.url, timeout=1.0) as client:
        client.stop()
        yield client


def _tcp(status: dict, side: str) -> np.ndarray:
    return np.asarray(status["arms"][side]["tcp_position"])


def test_status_reports_modes_poses_counters_and_keeps_wall_time(robot) -> None:
    status = robot.status()
    assert set(status["arms"]) == {"left", "right"}
    for arm in status["arms"].values():
        assert arm["mode"] == "cartesian" and arm["command"] == "idle"
        assert np.asarray(arm["tcp_position"]).shape == (3,) and np.asarray(arm["fingers"]).shape == (15,)
    assert {"eggplant", "cutting_board", "knife"} <= set(status["objects"])
    assert status["acknowledged"] == robot.sequence - 1  # the stop before it
    for key in ("packets", "messages", "dropped", "overruns", "ticks"):
        assert key in status["counters"]
    assert abs(status["wall_minus_sim_ms"]) < 100  # simulated time follows the wall clock
    time.sleep(0.3)
    later = robot.status()
    assert later["time"] - status["time"] == pytest.approx(0.3, abs=0.1)


def test_idle_holds_the_pose(robot) -> None:
    before = _tcp(robot.status(), "left")
    time.sleep(0.5)
    assert np.linalg.norm(_tcp(robot.status(), "left") - before) < 1e-3


def test_a_cartesian_posture_moves_the_hand_and_the_arm_then_idles(robot) -> None:
    start = robot.status()["arms"]["right"]
    goal = np.asarray(start["tcp_position"]) + [0.0, 0.0, 0.08]
    reply = robot.cartesian_posture("right", goal, start["tcp_quaternion"], duration=0.8)
    running = robot.status()["arms"]["right"]
    assert running["command"] == "cartesian_posture" and running["command_id"] == reply["command_id"]
    status = robot.wait("right", reply["command_id"], timeout=10)
    time.sleep(0.3)
    assert np.linalg.norm(_tcp(robot.status(), "right") - goal) < 0.01, _tcp(status, "right")


def test_kinesthetic_teaching_returns_a_1khz_recording(robot) -> None:
    number = robot.teach_start("left")["recording"]
    assert robot.status()["arms"]["left"]["mode"] == "gravity_compensation"
    time.sleep(0.6)
    assert robot.teach_stop("left")["recording"] == number
    recording = robot.recording(number)
    n = len(recording["time"])
    assert 400 <= n <= 1500 and recording["side"] == "left"
    assert np.allclose(np.diff(recording["time"]), 0.001)
    assert recording["joint_position"].shape == (n, 7) and recording["fingers"].shape == (n, 15)
    assert robot.status()["arms"]["left"]["mode"] == "cartesian"  # holds again
    with pytest.raises(CommandRefused, match="not being taught"):
        robot.teach_stop("left")


def _primitive():
    from dmpctl.task.loading import load_task
    from dmpctl.task.staleness import load_learned

    learned = load_learned(load_task(REPO_ROOT / "tasks" / "cut_eggplant.yaml"))
    return (learned[0] if isinstance(learned, tuple) else learned)[("left", "final")]


def test_an_executed_primitive_ends_at_its_goal_and_is_recorded(robot) -> None:
    step = _primitive()
    status = robot.status()["arms"]["left"]
    goal = np.concatenate([np.asarray(status["tcp_position"]) + [-0.05, 0.05, 0.05], status["tcp_quaternion"], status["finger_targets"]])
    reply = robot.execute("left", step.primitive, goal, duration=1.5, offset=[0.0, 0.0, 0.01])
    assert reply["samples"] == 1501
    robot.wait("left", reply["command_id"], timeout=15)
    time.sleep(0.3)
    reached = _tcp(robot.status(), "left")
    assert np.linalg.norm(reached - (goal[:3] + [0, 0, 0.01])) < 0.01, reached
    recording = robot.recording(reply["recording"])
    assert len(recording["time"]) >= 1501


def test_a_new_command_interrupts_a_running_one_from_where_the_arm_is(robot) -> None:
    start = robot.status()["arms"]["right"]
    p0, q0 = np.asarray(start["tcp_position"]), start["tcp_quaternion"]
    first = robot.cartesian_posture("right", p0 + [0, 0, 0.1], q0, duration=2.0)
    time.sleep(0.6)
    middle = _tcp(robot.status(), "right")
    assert 0.01 < middle[2] - p0[2] < 0.09  # on its way
    second = robot.cartesian_posture("right", middle + [0.0, -0.05, 0.0], q0, duration=0.6)
    assert second["command_id"] > first["command_id"]
    robot.wait("right", second["command_id"], timeout=10)
    time.sleep(0.3)
    end = _tcp(robot.status(), "right")
    assert end[2] - middle[2] < 0.03, (middle, end)  # the first goal (10 cm up) was abandoned
    assert end[1] == pytest.approx(middle[1] - 0.05, abs=0.015)


def _raw(served, session: int, sequence: int, command: str = "status", body: dict | None = None, sock=None) -> dict:
    sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(2.0)
    for packet in protocol.encode_message(COMMANDS[command], session, sequence, time.monotonic_ns(), protocol.encode_body(body or {})):
        sock.sendto(packet, served.server.address)
    assembler = protocol.Reassembler()
    while True:
        whole = assembler.add(*protocol.parse_packet(sock.recvfrom(65535)[0]), now=0.0)
        if whole is not None and whole[0].sequence == sequence:
            return protocol.decode_body(whole[1])


def test_a_duplicate_gets_the_same_reply_once_and_a_stale_one_is_refused(served, robot) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    session = 0xABCDEF
    status = robot.status()
    p, q = status["arms"]["left"]["tcp_position"], status["arms"]["left"]["tcp_quaternion"]
    body = {"side": "left", "position": np.asarray(p) + [0.0, 0.0, 0.02], "quaternion": np.asarray(q), "duration": 0.3}
    duplicates = served.server.counters.duplicates
    first = _raw(served, session, 10, "cartesian_posture", body, sock)
    again = _raw(served, session, 10, "cartesian_posture", body, sock)
    assert first == again and first["ok"]
    assert served.server.counters.duplicates == duplicates + 1
    stale = _raw(served, session, 9, "status", None, sock)
    assert not stale["ok"] and "stale sequence number 9" in stale["reason"]
    assert _raw(served, session, 11, "status", None, sock)["ok"]


def test_refusals_name_the_reason(robot) -> None:
    for call, message in ((lambda: robot.hand("middle", np.zeros(15)), "side must be one of left, right"),
                          (lambda: robot.hand("left", np.zeros(14)), "fingers must be 15 finite numbers"),
                          (lambda: robot.joint_posture("left", np.full(7, 9.0)), "outside the arm's joint ranges"),
                          (lambda: robot.cartesian_posture("left", [0.5, 0.2, 0.9], [2, 0, 0, 0]), "unit quaternion"),
                          (lambda: robot.recording(999, timeout=0.1), "no recording 999"),
                          (lambda: robot.reset({"chair": [0, 0, 0, 1, 0, 0, 0]}), "no free body 'chair'"),
                          (lambda: robot.call("execute", side="left", primitive={"kind": "Nope", "parameters": {}, "arrays": {}}),
                           "unknown primitive kind"),
                          (lambda: robot.stream("left", [5.0, 5.0, 5.0], [1, 0, 0, 0]), "more than 5 cm from the hand"),
                          (lambda: robot.call("hand", side="left", fingers=np.zeros(15), duraton=0.2),
                           "unknown argument 'duraton' of hand \\(expected: duration, fingers, side\\)")):
        with pytest.raises(CommandRefused, match=message):
            call()


def test_client_mistakes_are_one_line_errors(served) -> None:
    from dmpctl.errors import UsageError

    with Client(served.url) as robot:
        with pytest.raises(UsageError, match="unknown command 'fly'"):
            robot.call("fly")
        with pytest.raises(UsageError, match="arguments that cannot be sent"):
            robot.hand("left", np.zeros(15), duration=float("nan"))
    with pytest.raises(UsageError, match="cannot resolve 'nosuchhost.invalid'"):
        Client("udp://nosuchhost.invalid:47711")


def test_a_silent_streaming_client_leads_to_a_hold(robot) -> None:
    status = robot.status()["arms"]["left"]
    p, q = np.asarray(status["tcp_position"]), status["tcp_quaternion"]
    for k in range(10):  # 10 targets at 20 ms: within the 0.2 s timeout
        robot.stream("left", p + [0.0, 0.0, 0.002 * k], q)
        time.sleep(0.02)
    assert robot.status()["arms"]["left"]["command"] == "stream"
    time.sleep(0.5)  # silence
    after = robot.status()
    assert after["arms"]["left"]["command"] == "idle" and after["arms"]["left"]["mode"] == "cartesian"
    assert "not refreshed within 0.2 s" in after["last_error"]


def test_reset_places_an_object_and_puts_the_robot_back(robot) -> None:
    robot.cartesian_posture("left", _tcp(robot.status(), "left") + [0.0, 0.0, 0.05], [0, 1, 0, 0], duration=0.2)
    pose = np.asarray(robot.status()["objects"]["eggplant"])
    moved = pose + [0.03, -0.02, 0.002, 0, 0, 0, 0]  # 2 mm above its resting place: it settles
    reply = robot.reset({"eggplant": moved})
    time.sleep(0.3)
    status = robot.status()
    assert status["acknowledged"] == reply["command_id"]
    assert np.linalg.norm(np.asarray(status["objects"]["eggplant"][:3]) - moved[:3]) < 0.005
    assert status["arms"]["left"]["command"] == "idle"
    assert np.linalg.norm(_tcp(status, "left") - [0.6, 0.2, 0.9]) < 0.005  # the robot back at home


def test_ten_thousand_hostile_packets_while_an_arm_executes(served, robot) -> None:
    """Random bytes, truncated and bit-flipped packets, wrong versions, bad lengths, partial
    messages, stale replays: all dropped and counted; the step completes; the pace is kept."""
    rng = random.Random(20261216)
    good = protocol.encode_message(COMMANDS["status"], 5, 1, 0, protocol.encode_body({"pad": np.zeros(400)}))
    kinds = [
        lambda: rng.randbytes(rng.randint(0, 1400)),
        lambda: good[0][:rng.randint(0, len(good[0]) - 1)],
        lambda: (lambda p, i: p[:i] + bytes([p[i] ^ (1 << rng.randint(0, 7))]) + p[i + 1:])(good[1], rng.randrange(len(good[1]))),
        lambda: good[0][:4] + bytes([rng.randint(2, 255)]) + good[0][5:],
        lambda: _recrc(good[0][:24] + struct.pack("<I", rng.randint(protocol.MAX_MESSAGE + 1, 2**32 - 1)) + good[0][28:]),
        lambda: protocol.encode_message(COMMANDS["execute"], rng.getrandbits(32), 1, 0, b"\0" * 5000)[rng.randint(0, 4)],
        lambda: protocol.encode_message(COMMANDS["stop"], served.hostile_session, 1, 0, protocol.encode_body({}))[0],
    ]
    served.hostile_session = 0x5EED
    _raw(served, served.hostile_session, 1000)  # this session is at 1000: sequence 1 is stale
    status = robot.status()["arms"]["left"]
    before = served.server.counters
    dropped_before = sum(before.dropped.values())
    goal = np.asarray(status["tcp_position"]) + [0.0, 0.0, 0.04]
    reply = robot.cartesian_posture("left", goal, status["tcp_quaternion"], duration=1.5)
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    began = time.monotonic()
    for k in range(10_000):
        flood.sendto(kinds[k % len(kinds)](), served.server.address)
        if k % 200 == 199:
            time.sleep(0.002)  # bursts of 200: the kernel's receive buffer keeps them all
    robot.wait("left", reply["command_id"], timeout=20)
    time.sleep(0.3)
    after = robot.status()
    assert np.linalg.norm(_tcp(after, "left") - goal) < 0.01
    counted = after["counters"]["dropped_total"] - dropped_before + after["counters"]["refused"]
    assert counted >= 8000, after["counters"]  # (partial messages count once per message, on expiry)
    assert abs(after["wall_minus_sim_ms"]) < 100, after["wall_minus_sim_ms"]
    assert time.monotonic() - began < 20


def test_an_authenticated_server_talks_only_to_clients_with_the_secret() -> None:
    secret = b"a shared secret of some length"
    running = Running(secret=secret)
    try:
        with Client(running.url, secret=secret, timeout=0.5) as good:
            assert good.status()["ok"]
        with Client(running.url, timeout=0.2, retries=1) as bad, pytest.raises(ServerUnreachable):
            bad.status()
        assert running.server.counters.dropped["unauthenticated"] >= 2
    finally:
        running.close()


def test_off_loopback_needs_an_explicit_option_and_a_secret() -> None:
    from dmpctl.errors import UsageError
    from dmpctl.remote.server import ServerConfig

    with pytest.raises(UsageError, match="--allow-remote"):
        ServerConfig(host="0.0.0.0")
    with pytest.raises(UsageError, match="shared secret"):
        ServerConfig(host="0.0.0.0", allow_remote=True)
    ServerConfig(host="0.0.0.0", allow_remote=True, secret=b"x" * 16)


@pytest.mark.slow
def test_dmpctl_serve_stops_on_ctrl_c_holding_and_closes(tmp_path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    env.pop("DISPLAY", None)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    process = subprocess.Popen([sys.executable, "-m", "dmpctl.cli", "serve", "--port", str(port)], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with Client(f"udp://127.0.0.1:{port}", timeout=0.5, retries=40) as robot:
            assert robot.status()["arms"]["left"]["mode"] == "cartesian"
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    assert "serving the simulated Darias on udp://127.0.0.1:" in out and "stopped after" in err and "the arms hold" in err
    assert "Traceback" not in err


def _serve_child(args: list[str], env: dict) -> tuple[subprocess.Popen, int]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    process = subprocess.Popen([sys.executable, "-m", "dmpctl.cli", "serve", "--port", str(port), *args], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return process, port


def test_dmpctl_serve_logs_to_rerun_what_the_arms_did(tmp_path) -> None:
    """``serve --rrd``: the scene once, then the arms' series on the sim_time timeline, as ``run`` logs them."""
    pytest.importorskip("rerun")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_rerun_log import read_rrd, scalars_of

    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    env.pop("DISPLAY", None)
    rrd = tmp_path / "served.rrd"
    process, port = _serve_child(["--rrd", str(rrd), "--seconds", "6"], env)
    try:
        with Client(f"udp://127.0.0.1:{port}", timeout=0.5, retries=40) as robot:
            start = robot.status()["arms"]["left"]
            goal = np.asarray(start["tcp_position"]) + [0.0, 0.0, 0.06]
            robot.wait("left", robot.cartesian_posture("left", goal, start["tcp_quaternion"], duration=0.6)["command_id"], timeout=10)
        out, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0 and "Traceback" not in err, err
    chunks = read_rrd(rrd)
    assert any(path.startswith("/world/bodies/") for path in chunks)  # the scene
    t, z = scalars_of(chunks["/arms/left/position/actual"], 3)
    assert t[-1] - t[0] > 3.0  # the whole time served, not one tick
    assert z[:, 2].max() - z[0, 2] == pytest.approx(0.06, abs=0.01)  # the hand rose as commanded


# --------------------------------------------------------------------------------------------
# A task planned here, executed by the server


def test_the_servers_rollout_is_the_planners(tmp_path) -> None:
    """The server rolls a primitive out with the formulas of dmpctl.task.planning.plan_step (a
    world-relative step and a ``path: frame`` one, the cut, which follows the knife held in the hand)."""
    from dmpctl.remote.server import rollout_reference
    from dmpctl.task.frames import WORLD, compose, frame_pose, inverse
    from dmpctl.task.loading import load_task
    from dmpctl.task.planning import ArmState, ExecutionSettings, plan_step, step_goal
    from dmpctl.task.staleness import load_learned

    task_file = load_task(REPO_ROOT / "tasks" / "cut_eggplant.yaml")
    learned, _ = load_learned(task_file, relearn=False)
    rng = np.random.default_rng(3)
    objects = {"eggplant": (np.array([0.52, 0.27, 0.80]), np.array([0.96, 0.0, 0.0, 0.28])),
               "board": (np.array([0.58, -0.05, 0.78]), np.array([1.0, 0.0, 0.0, 0.0])), "knife": (np.zeros(3), np.array([1.0, 0, 0, 0]))}
    for side, name in (("left", "grasp_eggplant"), ("right", "cut")):
        step = learned[(side, name)]
        quaternion = rng.normal(size=4)
        state = ArmState(position=np.array([0.5, 0.1, 1.0]), quaternion=quaternion / np.linalg.norm(quaternion),
                         fingers=rng.uniform(0, 0.3, 15), velocity=rng.normal(scale=0.05, size=6))
        settings = ExecutionSettings.of_step(task_file.task, side, name, speed=2.0)
        held = None if step.tool is None else (np.array([0.02, -0.01, 0.1]), np.array([0.99, 0.1, 0.0, 0.05]) / np.linalg.norm([0.99, 0.1, 0.0, 0.05]))
        assert (held is not None) == (name == "cut")
        motion = plan_step(step, state, objects, settings, held=held)
        goal, fingers = step_goal(step, objects, settings)
        frame = None
        if settings.path == "frame" and step.goal_frame != WORLD:
            to_demo = compose(step.frame_pose_at_demo, inverse(frame_pose(step.goal_frame, objects)))
            frame = np.concatenate([to_demo.position, to_demo.quaternion])
        assert (frame is not None) == (name == "cut")
        reference = rollout_reference(step.primitive, np.concatenate([state.position, state.quaternion, state.fingers]),
                                      state.velocity, np.concatenate([goal.position, goal.quaternion, fingers]), motion.duration, frame,
                                      None if held is None else np.concatenate(held))
        assert len(reference) == len(motion)
        np.testing.assert_allclose(reference.position, motion.position, atol=1e-12)
        np.testing.assert_allclose(reference.quaternion, motion.quaternion, atol=1e-12)
        np.testing.assert_allclose(reference.velocity, motion.velocity, atol=1e-12)
        np.testing.assert_allclose(reference.fingers, motion.fingers, atol=1e-12)


@pytest.mark.slow
def test_a_task_run_through_the_server_passes_the_same_checks(tmp_path) -> None:
    """dmpctl run --server: box_in_tray at 3x planned here, executed by a server of its scene at
    1 kHz on the wall clock (about 19 s), judged by the same checks as an in-process run."""
    from dmpctl.remote.server import Server, ServerConfig
    from dmpctl.task.execution import run_task
    from dmpctl.task.initial_state import initial_simulation
    from dmpctl.task.loading import load_task
    from dmpctl.task.recording import load
    from dmpctl.task.remote_run import run_on_server

    task_file = load_task(REPO_ROOT / "tasks" / "box_in_tray.yaml")
    sim, _ = initial_simulation(task_file)
    server = Server(sim, ServerConfig(port=0))
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        remote = run_on_server(task_file, f"udp://127.0.0.1:{server.address[1]}", speed=3.0, out=tmp_path / "remote")
    finally:
        server.stop()
        thread.join(timeout=10)
    local = run_task(task_file, speed=3.0, out=tmp_path / "local")
    assert remote.outcome is not None and local.outcome is not None
    assert [(c.name, c.passed) for c in remote.outcome.checks] == [(c.name, c.passed) for c in local.outcome.checks]
    assert remote.succeeded and remote.stop is None
    assert [e.label for e in remote.executions] == [e.label for e in local.executions]
    for there, here in zip(remote.executions, local.executions):  # the same press, measured there and here (measured: within 0.04 N)
        assert there.press_n is not None and here.press_n is not None and abs(there.press_n - here.press_n) < 0.2, (there.label, there.press_n, here.press_n)
    files = sorted(p.name for p in (tmp_path / "remote").glob("*.npz"))
    assert files == sorted(p.name for p in (tmp_path / "local").glob("*.npz"))
    for name in files:  # the same layout as an in-process run's, within a few mm of it
        a, b = load(tmp_path / "remote" / name), load(tmp_path / "local" / name)
        assert a.object_names == b.object_names and a.objects.shape[1:] == b.objects.shape[1:]
        assert abs(a.n_samples - b.n_samples) <= 1
        assert np.linalg.norm(a.tcp_pos[-1] - b.tcp_pos[-1]) < 0.01
    summary = json.loads((tmp_path / "remote" / "run.json").read_text())
    assert summary["server"].startswith("udp://127.0.0.1:")


def test_a_server_run_says_which_goals_it_does_not_follow() -> None:
    """Over a server each step is planned once: the steps that follow their object or track their
    tool in process are named before the run (the shipped grasp, place and cut), none for
    box_in_tray."""
    from dmpctl.task.loading import load_task
    from dmpctl.task.remote_run import planned_once_over_a_server

    assert planned_once_over_a_server(load_task(REPO_ROOT / "tasks" / "cut_eggplant.yaml").task) == {
        "follow": ["left.grasp_eggplant", "left.place_on_board"], "tool": ["right.cut"]}
    assert planned_once_over_a_server(load_task(REPO_ROOT / "tasks" / "box_in_tray.yaml").task) == {"follow": [], "tool": []}
