"""``dmpctl serve``: the simulated Darias at 1 kHz on the wall clock behind a UDP command server,
as the paper's SL behind SL_robcom (section 4, Fig. 3).

Two threads. The *receive thread* reads datagrams, checks and reassembles them
(:mod:`dmpctl.remote.protocol`), checks the sequence number, parses the arguments and turns a
command into the simulator's commands (a primitive is rolled out into its 1 kHz reference
here, off the loop); a whole, valid command is handed to the loop through a bounded queue, and
the reply (acknowledgement or refusal with a reason) goes back at once. The *loop* (the caller
of :meth:`Server.serve`) runs the ticks at absolute deadlines ``t0 + k ms`` of a monotonic
clock, so simulated time never drifts from wall time; a tick that starts a whole period late
is an overrun, counted, and the loop catches up (ticks back to back), never silently
slowing the simulation down. Between commands every arm holds its pose under the impedance
controller (the simulator's idle). A command for an arm that is moving replaces its motion;
the new one starts where the arm is.

Sequence numbers are per client session and must increase: a message repeating the last one
(a client's retry after a lost reply) gets the same reply again and is not executed twice; an
older one is refused as stale.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import math
import queue
import socket
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from dmpctl.dmp.io import from_parts
from dmpctl.errors import OutputError, UsageError
from dmpctl.maths.rotations import (
    canonical,
    carry_motion,
    matrix_from_quat,
    quat_conjugate,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_slerp,
)
from dmpctl.remote import protocol
from dmpctl.remote.protocol import COMMAND_NAMES, ProtocolError
from dmpctl.robot.contract import CONTROL_PERIOD, SIDES
from dmpctl.sim.commands import ArmRecording, ExecuteReference, GoToPosture, GravityCompensation, Reference, SetFingers, Stop
from dmpctl.sim.controller import ArmMode
from dmpctl.sim.robot import Robot, minimum_jerk

if TYPE_CHECKING:  # the simulator's, imported where a simulated robot needs them (MuJoCo)
    from dmpctl.sim.simulation import Simulation
    from dmpctl.sim.teacher import VirtualTeacher

log = logging.getLogger("dmpctl.serve")

DEFAULT_PORT = 47707
PERIOD_NS = round(CONTROL_PERIOD * 1e9)
#: Largest step a streamed target may jump from the measured TCP (m).
MAX_STREAM_STEP = 0.05
#: A scripted teacher's limits: waypoints, a waypoint's duration or dwell (s), the whole demonstration (s).
MAX_TEACH_WAYPOINTS, MAX_TEACH_SEGMENT, MAX_TEACH_SECONDS = 64, 60.0, 120.0
_TEACHER_KEYS = {"waypoints", "seed", "timing_jitter", "drift", "tremor", "total_range"}
_WAYPOINT_KEYS = {"position", "quaternion", "fingers", "duration", "dwell"}
#: Samples of a recording per ``recording`` reply (42 floats a sample: about 84 kB, 70 packets).
RECORDING_CHUNK = 250
_RECORDING_FIELDS = ("time", "joint_position", "joint_velocity", "tcp_position", "tcp_quaternion", "tcp_velocity", "fingers")


#: The arguments each command takes (anything else is refused: a misspelt key must not be ignored).
ARGUMENTS: dict[str, set[str]] = {
    "status": set(), "joint_posture": {"side", "joints", "fingers", "duration"},
    "cartesian_posture": {"side", "position", "quaternion", "duration"}, "hand": {"side", "fingers", "duration"},
    "teach_start": {"side", "teacher"}, "teach_stop": {"side"}, "recording": {"id", "start", "count"},
    "execute": {"side", "primitive", "goal", "offset", "finger_offset", "duration", "start_velocity", "record", "frame", "held"},
    "stop": {"side"}, "reset": {"placements"}, "stream": {"side", "position", "quaternion"}, "state": set(),
}


class _Window:
    """The last ``size`` values of a quantity the loop measures, in a numpy ring it writes into
    (no allocation, no Python list), and their median and 99th percentile for status replies,
    computed at most every ``every`` seconds: sorting two minutes of ticks for every status (a
    client polls it at 200 Hz) took 8 ms of the interpreter each time, which the loop waited for."""

    def __init__(self, size: int, every: float = 0.25) -> None:
        self.values = np.zeros(size)
        self.n = 0  # values written so far
        self.every = every
        self._cached: tuple[float, tuple[float, float] | None] = (-math.inf, None)

    def add(self, value: float) -> None:
        self.values[self.n % len(self.values)] = value
        self.n += 1

    def samples(self) -> np.ndarray:
        """The values kept, in no particular order (a copy: the loop writes meanwhile)."""
        return self.values[:min(self.n, len(self.values))].copy()

    def clear(self) -> None:
        self.n = 0

    def percentiles(self) -> tuple[float, float] | None:
        """(p50, p99) of the values kept (None: none yet), at most ``every`` s old."""
        now = time.monotonic()
        if now - self._cached[0] >= self.every:
            samples = self.samples()
            result = (float(np.percentile(samples, 50)), float(np.percentile(samples, 99))) if len(samples) else None
            self._cached = (now, result)
        return self._cached[1]


class Refused(Exception):
    """A command the server does not carry out; the reason goes back to the client."""


@dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    #: shared secret: every packet must carry its HMAC (required off loopback)
    secret: bytes | None = None
    #: a streamed target older than this holds the arm (s)
    stream_timeout: float = 0.2
    queue_size: int = 16
    #: how often the loop publishes the state a ``status`` reply reads (ticks)
    publish_every: int = 10
    #: binding to an address other than loopback must be asked for (and needs ``secret``)
    allow_remote: bool = False

    def __post_init__(self) -> None:
        if not is_loopback(self.host):
            if not self.allow_remote:
                raise UsageError(f"--host {self.host}: not a loopback address; whoever can send packets to it can move "
                                 "the robot: add --allow-remote and a shared secret (--secret-file) to serve on it")
            if not self.secret:
                raise UsageError(f"--host {self.host}: serving off loopback needs a shared secret (--secret-file FILE): "
                                 "every packet is then authenticated (HMAC-SHA256)")
        if not 0 <= self.port <= 65535:
            raise UsageError(f"--port {self.port}: expected 0 to 65535")


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


@dataclass
class _Handover:
    """A parsed command on its way to the loop."""

    name: str
    session: int
    sequence: int
    sent_ns: int
    side: str | None
    commands: list[Any]
    ticks: int | None = None  # how long it runs, when known
    recording_id: int | None = None
    stream: bool = False
    placements: dict[str, np.ndarray] | None = None  # a reset's object poses
    teacher: VirtualTeacher | None = None  # a scripted person at the robot (teach_start)
    applied: threading.Event = field(default_factory=threading.Event)  # set by the loop
    query: Callable[[], dict[str, Any]] | None = None  # read on the loop, between two ticks
    result: dict[str, Any] | None = None


@dataclass
class _ServedRecording:
    """What an execution or a teaching recorded: the arm (the simulator's recorder) and, sampled
    by the loop after each tick like the arm's rows, the free bodies' poses and the hand's finger
    targets, with the states before its first tick and after its last."""

    side: str
    future: Future
    bodies: np.ndarray  # the free bodies' ids
    state_start: np.ndarray
    objects: list[np.ndarray] = field(default_factory=list)
    finger_targets: list[np.ndarray] = field(default_factory=list)
    hand_wrench: list[np.ndarray] = field(default_factory=list)  # simulated only: the hand's contact wrench
    finger_force: list[np.ndarray] = field(default_factory=list)
    state_end: np.ndarray | None = None
    arm: ArmRecording | None = None
    teacher: VirtualTeacher | None = None  # who taught it, when a scripted teacher did


@dataclass
class _Teaching:
    """A scripted teacher dragging an arm on the loop: ``ticks`` of its plan done so far."""

    teacher: VirtualTeacher
    recording_id: int
    ticks: int = 0


@dataclass
class _ArmActivity:
    command: str = "idle"
    command_id: int | None = None  # the session's sequence number of the command
    started_tick: int = 0
    ticks: int | None = None
    recording_id: int | None = None
    stream_deadline: float | None = None  # wall clock (monotonic s) a streamed target expires at


@dataclass
class Counters:
    packets: int = 0
    messages: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    refused: int = 0
    duplicates: int = 0
    overruns: int = 0
    ticks: int = 0
    max_lateness_ms: float = 0.0

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1


class Server:
    """A robot behind a UDP socket. ``serve()`` runs the loop in the calling thread until
    ``stop()`` (from any thread or a signal handler) or for ``seconds`` of wall time.

    ``sim``: the commanded robot, any :class:`~dmpctl.sim.robot.Robot`: the simulated Darias
    (:class:`~dmpctl.sim.Simulation`, with its objects, a state to reset to and the scripted
    teacher) or a robot behind :class:`~dmpctl.robot.interface.RobotIO` (joint state in, torques
    and finger targets out, kinematics and dynamics from Pinocchio), which has no objects to
    track here and refuses ``reset``, ``state`` and a scripted teacher."""

    def __init__(self, sim: Robot, config: ServerConfig | None = None,
                 on_tick: Callable[[Robot], None] | None = None, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.sim, self.config, self.on_tick, self.clock = sim, config or ServerConfig(), on_tick, clock
        #: the same robot when it is the simulator (its state, objects, scripted teacher), else None
        self.simulation: Simulation | None = cast("Simulation", sim) if sim.simulated else None
        self.counters = Counters()
        self._initial_fingers = sim.controller.finger_target.copy()
        self._queue: queue.Queue[_Handover] = queue.Queue(maxsize=self.config.queue_size)
        self._stopping = threading.Event()
        self._activity = {side: _ArmActivity() for side in SIDES}
        self._last_error = ""
        self._events_seen = len(sim.events)
        self._sessions: dict[int, tuple[int, list[bytes]]] = {}  # session -> (last sequence, its reply's packets)
        self._recordings: dict[int, _ServedRecording] = {}
        self._sampling: dict[int, _ServedRecording] = {}  # recordings running (loop thread only)
        self._pending_recordings: dict[int, tuple[str, Future]] = {}
        self._teaching: dict[str, _Teaching] = {}  # loop thread only
        self._teaching_ended: list[str] = []  # arms whose scripted teacher ended at the last tick
        simulation = self.simulation
        self._bodies = np.array([] if simulation is None else [simulation.model.body(b).id for b in simulation.mocap.bodies], dtype=np.int64)
        self._contacts = None  # what each hand presses with, sampled into recordings (the simulator's contacts)
        if simulation is not None:
            from dmpctl.sim.contact_wrench import HandContactSensor

            self._contacts = HandContactSensor(simulation.model, simulation.index)
        self._next_recording = 1
        self._lock = threading.Lock()
        self._snapshot: dict[str, Any] = {}
        self.lateness = _Window(120_000)  # ms, the last two minutes of ticks
        self.latency = _Window(10_000)  # ms, send to the first tick applying the command
        self._reassembler = protocol.Reassembler()
        self._start_ns: int | None = None
        # The first tick loads the compiled control law (a few hundred ms): paid here, before the
        # clock starts, so it is not the loop's first overrun.
        sim.step()
        self.initial_state = None if simulation is None else simulation.get_state()
        self._scene: dict[str, Any] | None = None
        if simulation is not None:
            from dmpctl.sim.simulation import model_digest

            self._scene = {"digest": model_digest(simulation.model), "nq": int(simulation.model.nq),
                           "nbody": int(simulation.model.nbody), "state_size": int(simulation.get_state().size)}
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        try:
            self.socket.bind((self.config.host, self.config.port))
        except OSError as error:
            self.socket.close()
            raise OutputError(f"cannot serve on {self.config.host}:{self.config.port}: {error.strerror or error}") from None
        self.socket.settimeout(0.05)
        self.address = self.socket.getsockname()
        self._receiver = threading.Thread(target=self._receive_loop, name="dmpctl-receive", daemon=True)
        self._publish()

    # --- the loop -------------------------------------------------------------------------------

    def serve(self, seconds: float | None = None) -> Counters:
        """Run the 1 kHz loop paced to the wall clock; returns the counters when stopped."""
        switch = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)  # the loop gets the interpreter back within 0.1 ms of a tick's deadline
        self._receiver.start()
        clock, counters = self.clock, self.counters
        start = self._start_ns = clock()
        end = None if seconds is None else start + round(seconds * 1e9)
        tick = 0
        try:
            while not self._stopping.is_set():
                deadline = start + tick * PERIOD_NS
                now = clock()
                if now < deadline:
                    time.sleep((deadline - now) * 1e-9)
                    now = clock()
                lateness = (now - deadline) * 1e-6
                self.lateness.add(lateness)
                if lateness > CONTROL_PERIOD * 1e3:
                    counters.overruns += 1
                counters.max_lateness_ms = max(counters.max_lateness_ms, lateness)
                if end is not None and now >= end:
                    break
                self._tick(tick)
                tick += 1
                counters.ticks = tick
        finally:
            self._hold_all()
            self._stopping.set()
            if self._receiver.is_alive():
                self._receiver.join(timeout=2.0)
            self.socket.close()
            sys.setswitchinterval(switch)
        return counters

    def _tick(self, tick: int) -> None:
        """One control period: hand-overs applied, streamed targets checked, the physics step."""
        sim = self.sim
        applied = []
        while True:
            try:
                handover = self._queue.get_nowait()
            except queue.Empty:
                break
            self._apply(handover)
            applied.append(handover)
        wall = time.monotonic()
        for side, activity in self._activity.items():
            if activity.stream_deadline is not None and wall > activity.stream_deadline:
                sim.submit(Stop(side))
                activity.stream_deadline = None
                activity.command = "idle"
                self._last_error = f"{side}: the streamed target was not refreshed within {self.config.stream_timeout:g} s: holding"
        for teaching in self._teaching.values():  # the person's force of this tick, let go at the last sample
            if teaching.ticks == len(teaching.teacher.plan) - 1:
                teaching.teacher.release()
            else:
                teaching.teacher.apply()
            teaching.ticks += 1
        try:
            sim.step()
        except Exception as error:  # a blow-up: reset to the start (a real robot: hold), tell the clients
            if self.simulation is not None:
                self._last_error = f"simulation: {error}; the scene was reset"
                assert self.initial_state is not None  # taken from the simulation at the start
                self.simulation.set_state(self.initial_state, finger_targets=self._initial_fingers)
            else:
                self._last_error = f"robot: {error}; holding"
                sim.submit(Stop(None))
            log.error("%s", self._last_error)
            self._events_seen = len(sim.events)
        if len(sim.events) > self._events_seen:
            self._last_error = str(sim.events[-1])
            self._events_seen = len(sim.events)
        if self.on_tick is not None:
            self.on_tick(sim)
        for side in self._teaching_ended:  # their hold took effect in this tick: now they are idle
            if self._activity[side].command == "teach":
                self._activity[side].command = "idle"
        self._teaching_ended.clear()
        for side, teaching in list(self._teaching.items()):
            if teaching.ticks >= len(teaching.teacher.plan) or sim.mode(side) is not ArmMode.GRAVITY_COMPENSATION:
                self._end_teaching(side)  # the demonstration is over (or a safety stop ended it): hold
                sim.submit(Stop(side))  # applied by the next tick, which then reports the arm idle
                self._teaching_ended.append(side)
        if self._sampling:
            self._sample()
        for side, activity in self._activity.items():
            if activity.command not in ("idle", "stream", "teach") and not sim.busy(side) and (
                    activity.ticks is None or sim.tick - activity.started_tick >= activity.ticks):
                activity.command, activity.ticks = "idle", None
        if applied or tick % self.config.publish_every == 0:
            self._publish()
        for handover in applied:  # the tick that applied them is over: their replies may go
            handover.applied.set()

    def _apply(self, handover: _Handover) -> None:
        sim = self.sim
        if handover.query is not None:  # a read of the state, between two ticks
            handover.result = handover.query()
            return
        for side in (SIDES if handover.side is None else (handover.side,)):
            if side in self._teaching and handover.name not in ("status", "state", "hand"):
                self._end_teaching(side)  # a new command for a taught arm: the teacher lets go
        if handover.recording_id is not None:
            with self._lock:
                side, future = self._pending_recordings.pop(handover.recording_id)
            self._sampling[handover.recording_id] = _ServedRecording(side, future, self._bodies, self._state(),
                                                                     teacher=handover.teacher)
            if handover.teacher is not None:
                self._teaching[side] = _Teaching(handover.teacher, handover.recording_id)
        for command in handover.commands:
            sim.submit(command)
        self.latency.add((self.clock() - handover.sent_ns) * 1e-6)
        sides = SIDES if handover.side is None else (handover.side,)
        for side in sides:
            activity = self._activity[side]
            if handover.name == "hand" and activity.command == "teach":
                continue  # the hand set while the arm is taught: the demonstration goes on (it records the hand too)
            activity.command = "idle" if handover.name in ("stop", "reset", "teach_stop") else (
                "teach" if handover.name == "teach_start" else handover.name)
            activity.command_id = handover.sequence
            activity.started_tick = sim.tick
            activity.ticks = handover.ticks
            activity.recording_id = handover.recording_id if handover.recording_id is not None else activity.recording_id
            activity.stream_deadline = (time.monotonic() + self.config.stream_timeout) if handover.stream else None
        if handover.placements is not None:
            self._reset(handover.placements)

    def _sample(self) -> None:
        """One row of each running recording, as the arm's recorder took it this tick (a
        recording that ended this tick took no row of it)."""
        targets = self.sim.controller.finger_target
        if self._contacts is not None and self._sampling and self.simulation is not None:
            self._contacts.measure(self.simulation.data)
        for number, record in list(self._sampling.items()):
            if record.future.done():
                record.arm = record.future.result()
                record.state_end = self._state()
                del self._sampling[number]
                with self._lock:
                    self._recordings[number] = record
                    while len(self._recordings) > 64:  # bounded: the oldest go
                        del self._recordings[min(self._recordings)]
                continue
            if self.simulation is not None:
                d = self.simulation.data
                record.objects.append(np.concatenate([d.xpos[record.bodies], d.xquat[record.bodies]], axis=1))
                if self._contacts is not None:
                    arm = self.sim.side_index(record.side)
                    record.hand_wrench.append(self._contacts.wrench[arm].copy())
                    record.finger_force.append(self._contacts.finger_force[arm].copy())
            else:
                record.objects.append(np.zeros((0, 7)))
            record.finger_targets.append(targets[self.sim.side_index(record.side)].copy())

    def _state(self) -> np.ndarray:
        """The simulator's whole state (a robot's: none)."""
        return np.zeros(0) if self.simulation is None else self.simulation.get_state()

    def _reset(self, placements: dict[str, np.ndarray]) -> None:
        """The scene as the server started it, then the objects placed (between two ticks)."""
        sim = self.simulation
        assert sim is not None and self.initial_state is not None  # reset is refused for a robot that is not simulated
        for side in list(self._teaching):
            self._end_teaching(side)
        sim.set_state(self.initial_state, finger_targets=self._initial_fingers)
        for body, pose in placements.items():
            sim.place_body(body, pose[:3], pose[3:])
        self._events_seen = len(sim.events)
        self._last_error = ""  # a new start
        self._publish()

    def _end_teaching(self, side: str) -> None:
        """The scripted teacher of an arm lets go (its force taken off) and is forgotten."""
        teaching = self._teaching.pop(side, None)
        if teaching is not None:
            teaching.teacher.release()

    def _hold_all(self) -> None:
        """Stop every arm where it is (the server is stopping) and run one tick so it takes effect."""
        self.sim.submit(Stop(None))
        with contextlib.suppress(Exception):  # already diverged: nothing more to hold
            self.sim.step()

    def stop(self) -> None:
        self._stopping.set()

    def _publish(self) -> None:
        """The state a ``status`` reply reads, copied by the loop (the receive thread never reads
        the simulator)."""
        sim, ctrl = self.sim, self.sim.controller
        arms = {}
        for side in SIDES:
            arm = sim.side_index(side)
            activity = self._activity[side]
            progress = None
            if activity.ticks:
                progress = min(1.0, (sim.tick - activity.started_tick) / activity.ticks)
            arms[side] = {
                "mode": sim.mode(side).value, "command": activity.command, "command_id": activity.command_id,
                "progress": progress, "recording": activity.recording_id,
                "tcp_position": ctrl.tcp_position[arm].copy(), "tcp_quaternion": ctrl.tcp_quaternion[arm].copy(),
                "tcp_velocity": ctrl.tcp_velocity[arm].copy(), "joints": ctrl.q[arm].copy(),
                "fingers": ctrl.fingers[arm].copy(), "finger_targets": ctrl.finger_target[arm].copy(),
            }
            aim = sim.aimed_motion(side)  # where a new reference starts (the press carried over)
            arms[side].update(aim_position=aim[0], aim_quaternion=aim[1], aim_velocity=aim[2])
        simulation = self.simulation
        objects = {} if simulation is None else {
            body: np.concatenate([pose.position, pose.quaternion]) for body, pose in simulation.mocap.poses().items()}
        wall = None if self._start_ns is None else (self.clock() - self._start_ns) * 1e-9
        drift = None if wall is None else (wall - self.counters.ticks * CONTROL_PERIOD) * 1e3  # ticks served, whatever a reset did to sim.time
        snapshot: dict[str, Any] = {"time": sim.time, "tick": sim.tick, "wall_time": wall, "wall_minus_sim_ms": drift, "arms": arms, "objects": objects}
        if simulation is not None and simulation.cutting is not None:
            snapshot["cut"] = {"depth": float(simulation.cutting.depth), "through": bool(simulation.cutting.cut_through)}
        self._snapshot = snapshot  # one reference swap: the receive thread reads whole snapshots

    # --- the receive thread ---------------------------------------------------------------------

    def _receive_loop(self) -> None:
        sock, counters = self.socket, self.counters
        while not self._stopping.is_set():
            try:
                packet, address = sock.recvfrom(65535)
            except TimeoutError:
                self._reassembler.expire(time.monotonic())
                continue
            except OSError:
                if self._stopping.is_set():
                    return
                continue
            counters.packets += 1
            try:
                self._receive(packet, address)
            except Exception as error:  # never let one bad message end the thread
                counters.drop("internal")
                log.exception("dropped a message: %s", error)

    def _receive(self, packet: bytes, address: tuple[str, int]) -> None:
        counters = self.counters
        try:
            header, payload = protocol.parse_packet(packet, self.config.secret)
        except ProtocolError as error:
            counters.drop(error.reason)
            return
        if header.is_reply:
            counters.drop("reply")
            return
        whole = self._reassembler.add(header, payload, time.monotonic())
        for reason, n in self._reassembler.dropped.items():
            counters.dropped[reason] = counters.dropped.get(reason, 0) + n
        self._reassembler.dropped.clear()
        if whole is None:
            return
        header, body = whole
        counters.messages += 1
        last = self._sessions.get(header.session)
        if last is not None and header.sequence <= last[0]:
            if header.sequence == last[0]:  # a retry: the same reply, not executed again
                counters.duplicates += 1
                for sent in last[1]:
                    self._send(sent, address)
            else:
                counters.drop("stale")
                self._reply(header, address, {"ok": False, "reason": f"stale sequence number {header.sequence} "
                                                                    f"(the last was {last[0]})"}, remember=False)
            return
        try:
            name = COMMAND_NAMES.get(header.command)
            if name is None:
                raise Refused(f"unknown command id {header.command}")
            try:
                args = protocol.decode_body(body)
            except ProtocolError as error:
                counters.drop("malformed")
                raise Refused(str(error)) from None
            unknown = sorted(set(args) - ARGUMENTS[name])
            if unknown:
                raise Refused(f"unknown argument {unknown[0]!r} of {name} (expected: {', '.join(sorted(ARGUMENTS[name])) or 'none'})")
            result = getattr(self, f"_command_{name}")(header, args)
            reply = {"ok": True, **(result or {})}
        except Refused as refusal:
            counters.refused += 1
            reply = {"ok": False, "reason": str(refusal)}
        self._reply(header, address, reply)

    def _reply(self, header: protocol.Header, address: tuple[str, int], reply: dict[str, Any], remember: bool = True) -> None:
        packets = protocol.encode_message(header.command, header.session, header.sequence, self.clock(),
                                          protocol.encode_body(reply), self.config.secret, reply=True)
        if remember:
            self._sessions[header.session] = (header.sequence, packets)
            if len(self._sessions) > 1024:  # bounded: forget the oldest sessions
                for session in list(self._sessions)[:256]:
                    del self._sessions[session]
        for packet in packets:
            self._send(packet, address)

    def _send(self, packet: bytes, address: tuple[str, int]) -> None:
        try:
            self.socket.sendto(packet, address)
        except OSError:
            self.counters.drop("send")

    def _hand_over(self, handover: _Handover) -> dict[str, Any]:
        try:
            self._queue.put_nowait(handover)
        except queue.Full:
            raise Refused(f"busy: {self.config.queue_size} commands are waiting for the loop") from None
        # The reply follows the tick that applied it (within a millisecond or two): a status asked
        # after the reply shows the command running. A stalled loop does not hold the reply long.
        applied = handover.applied.wait(timeout=0.1)
        return {"command_id": handover.sequence, "applied": applied}


    # --- commands (receive thread: parse, check, turn into the simulator's commands) -------------

    def _command_status(self, header: protocol.Header, args: dict[str, Any]) -> dict[str, Any]:
        counters = self.counters
        lateness = self.lateness.percentiles() or (0.0, 0.0)
        latency = self.latency.percentiles() or (None, None)
        return {
            **self._snapshot,
            "scene": self._scene,
            "last_error": self._last_error,
            "acknowledged": self._sessions.get(header.session, (None,))[0],
            "counters": {"packets": counters.packets, "messages": counters.messages, "refused": counters.refused,
                         "duplicates": counters.duplicates, "dropped": dict(counters.dropped),
                         "dropped_total": sum(counters.dropped.values()), "overruns": counters.overruns,
                         "ticks": counters.ticks, "max_lateness_ms": counters.max_lateness_ms},
            "timing": {"lateness_ms_p50": lateness[0], "lateness_ms_p99": lateness[1],
                       "latency_ms_p50": latency[0], "latency_ms_p99": latency[1]},
        }

    def _side(self, args: dict[str, Any]) -> str:
        side = args.get("side")
        if side not in SIDES:
            raise Refused(f"side must be one of {', '.join(SIDES)}, got {side!r}")
        return side

    @staticmethod
    def _vector(args: dict[str, Any], name: str, size: int, default: np.ndarray | None = None) -> np.ndarray:
        value = args.get(name)
        if value is None and default is not None:
            return default
        array = np.asarray(value, dtype=float) if isinstance(value, (list, np.ndarray)) else None
        if array is None or array.shape != (size,) or not np.all(np.isfinite(array)):
            raise Refused(f"{name} must be {size} finite numbers")
        return array

    @staticmethod
    def _duration(args: dict[str, Any], default: float, name: str = "duration") -> float:
        value = args.get(name, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (CONTROL_PERIOD <= value <= 600):
            raise Refused(f"{name} must be a number of seconds from {CONTROL_PERIOD} to 600, got {value!r}")
        return float(value)

    def _arm_state(self, side: str) -> dict[str, Any]:
        return self._snapshot["arms"][side]

    def _command_joint_posture(self, header, args):
        side = self._side(args)
        joints = self._vector(args, "joints", 7)
        lower, upper = self.sim.controller.plant.arm_range[self.sim.side_index(side)].T
        if np.any(joints < lower) or np.any(joints > upper):
            raise Refused("joints outside the arm's joint ranges")
        fingers = None if args.get("fingers") is None else self._vector(args, "fingers", 15)
        duration = self._duration(args, 3.0)
        return self._hand_over(_Handover("joint_posture", header.session, header.sequence, header.timestamp_ns, side,
                                         [GoToPosture(side, joints, fingers, duration)], ticks=round(duration / CONTROL_PERIOD)))

    def _command_cartesian_posture(self, header, args):
        side = self._side(args)
        position = self._vector(args, "position", 3)
        quaternion = self._vector(args, "quaternion", 4)
        if abs(np.linalg.norm(quaternion) - 1) > 1e-3:
            raise Refused("quaternion must be a unit quaternion (w, x, y, z)")
        duration = self._duration(args, 3.0)
        state = self._arm_state(side)
        reference = _minimum_jerk_reference(state["tcp_position"], state["tcp_quaternion"], position, quaternion, duration)
        return self._hand_over(_Handover("cartesian_posture", header.session, header.sequence, header.timestamp_ns, side,
                                         [ExecuteReference(side, reference)], ticks=len(reference)))

    def _command_hand(self, header, args):
        side = self._side(args)
        fingers = self._vector(args, "fingers", 15)
        duration = self._duration(args, 0.5)
        return self._hand_over(_Handover("hand", header.session, header.sequence, header.timestamp_ns, side,
                                         [SetFingers(side, fingers, duration)], ticks=round(duration / CONTROL_PERIOD)))

    def _new_recording(self, side: str) -> tuple[int, Future]:
        with self._lock:
            number = self._next_recording
            self._next_recording += 1
        future: Future = Future()
        with self._lock:
            self._pending_recordings[number] = (side, future)
        return number, future

    def _command_teach_start(self, header, args):
        """Gravity compensation with recording on. Without ``teacher`` a person moves the arm (the
        server's viewer) until ``teach_stop``; with it, a scripted person at the robot drags the
        hand through forces along world waypoints (:class:`~dmpctl.sim.teacher.VirtualTeacher`)
        and the teaching ends by itself with the demonstration."""
        side = self._side(args)
        teacher = None if args.get("teacher") is None else self._scripted_teacher(side, args["teacher"])
        number, future = self._new_recording(side)
        self._hand_over(_Handover("teach_start", header.session, header.sequence, header.timestamp_ns, side,
                                  [GravityCompensation(side, record=True, result=future)], recording_id=number,
                                  teacher=teacher, ticks=None if teacher is None else len(teacher.plan)))
        reply = {"command_id": header.sequence, "recording": number}
        if teacher is not None:
            reply["samples"] = len(teacher.plan)
        return reply

    def _scripted_teacher(self, side: str, spec: Any) -> VirtualTeacher:
        """The teacher of a ``teach_start``: its plan from the arm's pose now (checked, bounded)."""
        if self.simulation is None:
            raise Refused("a scripted teacher drags the simulated robot only: here a person moves the arm (teach_start without a teacher)")
        from dmpctl.sim.teacher import HumanVariability, TeachWaypoint, VirtualTeacher, plan_demonstration

        if not isinstance(spec, dict):
            raise Refused("teacher must be an object {waypoints, seed, timing_jitter, drift, tremor, total_range}")
        unknown = sorted(set(spec) - _TEACHER_KEYS)
        if unknown:
            raise Refused(f"unknown teacher key {unknown[0]!r} (expected: {', '.join(sorted(_TEACHER_KEYS))})")
        points = spec.get("waypoints")
        if not isinstance(points, list) or not 0 < len(points) <= MAX_TEACH_WAYPOINTS:
            raise Refused(f"teacher.waypoints must be a list of 1 to {MAX_TEACH_WAYPOINTS} waypoints")
        waypoints = []
        for k, point in enumerate(points):
            if not isinstance(point, dict) or set(point) - _WAYPOINT_KEYS:
                raise Refused(f"teacher.waypoints[{k}] must be an object with keys among {', '.join(sorted(_WAYPOINT_KEYS))}")
            where = f"teacher.waypoints[{k}]."
            try:
                position = self._vector(point, "position", 3)
                quaternion = None if point.get("quaternion") is None else self._vector(point, "quaternion", 4)
                fingers = None if point.get("fingers") is None else self._vector(point, "fingers", 15)
            except Refused as refusal:
                raise Refused(where + str(refusal)) from None
            if quaternion is not None and abs(np.linalg.norm(quaternion) - 1) > 1e-3:
                raise Refused(where + "quaternion must be a unit quaternion (w, x, y, z)")
            duration = _number(point, "duration", 1.0, CONTROL_PERIOD, MAX_TEACH_SEGMENT, where)
            dwell = _number(point, "dwell", 0.0, 0.0, MAX_TEACH_SEGMENT, where)
            waypoints.append(TeachWaypoint(position, quaternion, fingers, duration, dwell))
        seed = spec.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise Refused("teacher.seed must be a whole number from 0 to 2^63 - 1")
        variability = HumanVariability(seed=seed, timing_jitter=_number(spec, "timing_jitter", 0.12, 0.0, 0.5, "teacher."),
                                       drift=_number(spec, "drift", 0.003, 0.0, 0.05, "teacher."),
                                       tremor=_number(spec, "tremor", 0.0005, 0.0, 0.01, "teacher."))
        total_range = spec.get("total_range")
        if total_range is not None:
            bounds = self._vector({"total_range": total_range}, "total_range", 2)
            if not 0 < bounds[0] <= bounds[1] <= MAX_TEACH_SECONDS:
                raise Refused(f"teacher.total_range must be [shortest, longest] within (0, {MAX_TEACH_SECONDS:g}] s")
            total_range = (float(bounds[0]), float(bounds[1]))
        state = self._arm_state(side)
        plan = plan_demonstration(state["tcp_position"], state["tcp_quaternion"], waypoints, variability, total_range)
        if plan.duration > MAX_TEACH_SECONDS:
            raise Refused(f"the demonstration would last {plan.duration:.1f} s, more than {MAX_TEACH_SECONDS:g} s")
        return VirtualTeacher(self.simulation, side, plan)

    def _command_teach_stop(self, header, args):
        side = self._side(args)
        activity = self._activity[side]
        if activity.command != "teach":
            raise Refused(f"the {side} arm is not being taught")
        self._hand_over(_Handover("teach_stop", header.session, header.sequence, header.timestamp_ns, side, [Stop(side)]))
        return {"command_id": header.sequence, "recording": activity.recording_id}

    def _command_recording(self, header, args):
        number, start = args.get("id"), args.get("start", 0)
        count = args.get("count", RECORDING_CHUNK)
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (number, start, count)) or start < 0 or not 0 < count <= RECORDING_CHUNK:
            raise Refused(f"recording needs an integer id, start >= 0 and 0 < count <= {RECORDING_CHUNK}")
        with self._lock:
            record = self._recordings.get(number)
        if record is None or record.arm is None:
            raise Refused(f"no recording {number} (not finished yet, or not kept: the server keeps the last 64)")
        recording = record.arm
        n = min(len(recording), len(record.objects))
        part = {name: getattr(recording, name)[start:min(start + count, n)] for name in _RECORDING_FIELDS}
        part["objects"] = np.array(record.objects[start:min(start + count, n)]).reshape(-1, len(record.bodies), 7)
        part["finger_targets"] = np.array(record.finger_targets[start:min(start + count, n)]).reshape(-1, 15)
        if record.hand_wrench:  # a simulated robot's
            part["hand_wrench"] = np.array(record.hand_wrench[start:min(start + count, n)]).reshape(-1, 6)
            part["finger_force"] = np.array(record.finger_force[start:min(start + count, n)]).reshape(-1, 5)
        reply = {"side": recording.side, "samples": n, "start": start, "arrays": part}
        if start == 0:
            assert record.state_end is not None  # set when the recording ended
            reply.update(object_names=[] if self.simulation is None else list(self.simulation.mocap.bodies), state_start=record.state_start, state_end=record.state_end)
            if record.teacher is not None:
                plan, gains = record.teacher.plan, record.teacher.gains
                reply["teacher"] = {"lag": record.teacher.lag.summary(),
                                    "segments": [[round(a, 4), round(b, 4)] for a, b in plan.durations],
                                    "reference_end": [float(v) for v in plan.position[-1]],
                                    "gains": {"stiffness": gains.stiffness, "damping": gains.damping,
                                              "rotational_stiffness": gains.rotational_stiffness,
                                              "rotational_damping": gains.rotational_damping}}
        return reply

    def _command_state(self, header, args):
        """The simulator's whole state, read between two ticks: a client with the same scene
        rebuilds the physics from it (the final state a run is judged in)."""
        sim = self.simulation
        if sim is None:
            raise Refused("this robot is not simulated: it has no state to send (status has the arms')")

        def read() -> dict[str, Any]:
            return {"time": sim.time, "state": sim.get_state(), "ctrl": sim.data.ctrl.copy(),
                    "finger_targets": sim.controller.finger_target.copy(), "nq": int(sim.model.nq), "nbody": int(sim.model.nbody)}

        handover = _Handover("state", header.session, header.sequence, header.timestamp_ns, None, [], query=read)
        self._hand_over(handover)
        if handover.result is None:
            raise Refused("the loop did not answer within 0.1 s")
        return handover.result

    def _command_execute(self, header, args):
        """A learned primitive run from where the arm is to a goal: the paper's execution command
        (the weights and the goal offsets travel with it)."""
        side = self._side(args)
        spec = args.get("primitive")
        if not isinstance(spec, dict):
            raise Refused("primitive must be an object {kind, parameters, arrays}")
        arrays = spec.get("arrays")
        if not isinstance(arrays, dict) or not all(isinstance(v, np.ndarray) for v in arrays.values()):
            raise Refused("primitive.arrays must map names to arrays")
        try:
            primitive = from_parts(spec.get("kind"), spec.get("parameters"), arrays, "primitive")
        except ValueError as error:
            raise Refused(str(error)) from None
        n_extra = getattr(primitive, "n_extra", None)
        if n_extra != 15:
            raise Refused("the primitive must be a PoseDMP with the 15 finger joints as extra dimensions")
        goal = self._vector(args, "goal", 7 + 15)
        offset = self._vector(args, "offset", 3, np.zeros(3))
        finger_offset = self._vector(args, "finger_offset", 15, np.zeros(15))
        duration = self._duration(args, 1.0)
        record = bool(args.get("record", True))
        frame = None if args.get("frame") is None else self._vector(args, "frame", 7)
        if frame is not None and abs(np.linalg.norm(frame[3:]) - 1) > 1e-6:
            raise Refused("frame must be a rigid transform [x, y, z, qw, qx, qy, qz] with a unit quaternion")
        held = None if args.get("held") is None else self._vector(args, "held", 7)
        if held is not None and (abs(np.linalg.norm(held[3:]) - 1) > 1e-6 or np.linalg.norm(held[:3]) > 0.5):
            raise Refused("held must be a held tool's pose in the TCP's frame [x, y, z, qw, qx, qy, qz]: a unit quaternion, within 0.5 m")
        state = self._arm_state(side)
        start = np.concatenate([state["aim_position"], state["aim_quaternion"], state["finger_targets"]])
        start_velocity = self._vector(args, "start_velocity", 6, state["aim_velocity"])
        target = goal.copy()
        target[:3] += offset
        target[7:] += finger_offset
        try:
            reference = rollout_reference(primitive, start, start_velocity, target, duration, frame, held)
        except (ValueError, FloatingPointError) as error:
            raise Refused(f"the primitive cannot be rolled out: {error}") from None
        if not (np.all(np.isfinite(reference.position)) and np.all(np.isfinite(np.asarray(reference.velocity)))):
            raise Refused("the rollout is not finite")
        number, future = self._new_recording(side) if record else (None, None)
        self._hand_over(_Handover("execute", header.session, header.sequence, header.timestamp_ns, side,
                                  [ExecuteReference(side, reference, record=record, result=future)],
                                  ticks=len(reference), recording_id=number))
        return {"command_id": header.sequence, "recording": number, "samples": len(reference)}

    def _command_stream(self, header, args):
        """A target pose to hold now, to be refreshed within the stream timeout (else: hold)."""
        side = self._side(args)
        position = self._vector(args, "position", 3)
        quaternion = self._vector(args, "quaternion", 4)
        if abs(np.linalg.norm(quaternion) - 1) > 1e-3:
            raise Refused("quaternion must be a unit quaternion (w, x, y, z)")
        if np.linalg.norm(position - self._arm_state(side)["tcp_position"]) > MAX_STREAM_STEP:
            raise Refused(f"a streamed target more than {MAX_STREAM_STEP * 100:.0f} cm from the hand")
        reference = Reference(position=position[None], quaternion=quaternion[None])
        return self._hand_over(_Handover("stream", header.session, header.sequence, header.timestamp_ns, side,
                                         [ExecuteReference(side, reference)], stream=True))

    def _command_stop(self, header, args):
        side = args.get("side")
        if side is not None:
            side = self._side(args)
        return self._hand_over(_Handover("stop", header.session, header.sequence, header.timestamp_ns, side, [Stop(side)]))

    def _command_reset(self, header, args):
        if self.simulation is None:
            raise Refused("this robot is not simulated: it cannot be reset (move it with joint_posture)")
        placements = args.get("placements", {})
        if not isinstance(placements, dict):
            raise Refused("placements must map body names to [x, y, z, qw, qx, qy, qz]")
        tracked = set(self.simulation.mocap.bodies)
        poses = {}
        for body, pose in placements.items():
            if body not in tracked:
                raise Refused(f"no free body {body!r} in the scene (known: {', '.join(sorted(tracked))})")
            pose = self._vector({"pose": pose}, "pose", 7)
            if abs(np.linalg.norm(pose[3:]) - 1) > 1e-3:
                raise Refused(f"{body}: the quaternion must be unit")
            poses[body] = pose
        return self._hand_over(_Handover("reset", header.session, header.sequence, header.timestamp_ns, None,
                                         [Stop(None)], placements=poses))


def _number(args: dict[str, Any], name: str, default: float, low: float, high: float, where: str = "") -> float:
    """A number argument within [low, high] (refused otherwise, naming it)."""
    value = args.get(name, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise Refused(f"{where}{name} must be a number from {low:g} to {high:g}, got {value!r}")
    return float(value)


def rollout_reference(primitive: Any, start: np.ndarray, start_velocity: np.ndarray, goal: np.ndarray, duration: float,
                      frame: np.ndarray | None = None, held: np.ndarray | None = None) -> Reference:
    """A pose primitive's 1 kHz reference from ``start`` (TCP position, quaternion, 15 finger
    targets) at ``start_velocity`` (6, world) to ``goal`` (the same layout) in ``duration``
    (whole periods). With ``frame`` (a rigid motion T, [x, y, z, qw, qx, qy, qz]) the primitive
    runs where it was taught: start and goal are carried by T, the rollout carried back by T⁻¹,
    so the taught path turns with the goal's frame (``path: frame``; the same formulas as
    :func:`dmpctl.task.planning.plan_step`, which a test checks this against). With ``held`` (a
    held tool's pose in the TCP's frame, 7) the primitive and ``goal`` are the tool's: the TCP's
    start is carried to the tool, the tool's rollout back to the TCP that carries it."""
    if held is not None:
        offset_position, offset_quaternion = held[:3], quat_normalize(held[3:])
        position, quaternion, velocity = carry_motion(start[:3], start[3:7], start_velocity, offset_position, offset_quaternion)
        tool = rollout_reference(primitive, np.concatenate([position, quaternion, start[7:]]), velocity, goal, duration, frame)
        assert tool.velocity is not None  # a rollout's reference carries its velocity
        back_quaternion = quat_conjugate(offset_quaternion)
        back_position = -matrix_from_quat(back_quaternion) @ offset_position
        position, quaternion, velocity = carry_motion(tool.position, tool.quaternion, tool.velocity, back_position, back_quaternion)
        return Reference(position=position, quaternion=quaternion, velocity=velocity, fingers=tool.fingers)
    n_periods = max(1, round(duration / CONTROL_PERIOD))
    if frame is None:
        t_pos, t_quat = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    else:
        t_pos, t_quat = frame[:3], quat_normalize(frame[3:])
    turn = matrix_from_quat(t_quat)
    carried = np.concatenate([turn @ start[:3] + t_pos, quat_normalize(quat_multiply(t_quat, start[3:7])), start[7:]])
    aim = np.concatenate([turn @ goal[:3] + t_pos, quat_normalize(quat_multiply(t_quat, goal[3:7])), goal[7:]])
    velocity0 = np.concatenate([turn @ start_velocity[:3], turn @ start_velocity[3:], np.zeros(len(start) - 7)])
    rollout = primitive.rollout(dt=CONTROL_PERIOD, duration=n_periods * CONTROL_PERIOD, start=carried, goal=aim,
                                start_velocity=velocity0)
    y, yd = rollout.y, rollout.yd
    back = quat_conjugate(t_quat)
    position = (y[:, :3] - t_pos) @ turn  # rows times turn⁻¹ᵀ = turn
    quaternion = quat_normalize(quat_multiply(back, y[:, 3:7]))
    velocity = np.concatenate([yd[:, :3] @ turn, yd[:, 3:6] @ turn], axis=1)
    return Reference(position=position, quaternion=quaternion, velocity=velocity, fingers=y[:, 7:])


def _minimum_jerk_reference(p0: np.ndarray, q0: np.ndarray, p1: np.ndarray, q1: np.ndarray, duration: float) -> Reference:
    """A straight line and the shorter slerp, both on one minimum-jerk profile, at 1 kHz, with
    their velocities (the controller's feed-forward)."""
    n = max(2, round(duration / CONTROL_PERIOD) + 1)
    s, ds = minimum_jerk(np.linspace(0.0, 1.0, n))
    rate = ds / ((n - 1) * CONTROL_PERIOD)
    rotation = quat_log(canonical(quat_multiply(q1, quat_conjugate(q0))))  # world-frame rotation vector
    velocity = np.concatenate([rate[:, None] * (p1 - p0), rate[:, None] * rotation], axis=1)
    return Reference(position=p0 + s[:, None] * (p1 - p0), quaternion=quat_slerp(q0, q1, s), velocity=velocity)
