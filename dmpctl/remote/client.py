"""The Python client of ``dmpctl serve`` (no ROS, no MuJoCo needed: numpy and the protocol).

    from dmpctl.remote.client import Client
    robot = Client("udp://127.0.0.1:47707")
    robot.status()["arms"]["left"]["mode"]
    robot.joint_posture("left", joints, duration=2.0); robot.wait("left")
    number = robot.teach_start("right")["recording"]; ...; robot.teach_stop("right")
    recording = robot.recording(number)          # a dict of 1 kHz arrays
    robot.execute("left", primitive, goal, duration=6.0)   # a learned PoseDMP, the goal (7 + 15)

Every call blocks until its reply (or raises :class:`CommandRefused` with the server's reason, or
:class:`ServerUnreachable` when no reply came after the retries). A lost datagram is sent again
under the same sequence number, so the server never runs a command twice.
"""

from __future__ import annotations

import os
import socket
import struct
import time
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from dmpctl.dmp.io import to_parts
from dmpctl.errors import DmpctlError, UsageError
from dmpctl.remote import protocol
from dmpctl.remote.protocol import COMMANDS, ProtocolError


class CommandRefused(DmpctlError):
    """The server refused a command (the reason is the message)."""


class ServerUnreachable(DmpctlError):
    """No reply from the server within the timeout, after every retry."""


def parse_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` as (host, port); anything else is a :class:`UsageError`."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "udp" or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise UsageError(f"{url!r}: expected udp://HOST:PORT (for example udp://127.0.0.1:47707)")
    return parts.hostname, port


def read_secret(path: str | os.PathLike) -> bytes:
    """A shared secret from a file, as ``dmpctl serve --secret-file`` reads it: its bytes with
    leading and trailing whitespace (a final newline) removed; at least 16 bytes."""
    from dmpctl.fileio import read_bytes

    secret = read_bytes(path, "secret file", 4096).strip()
    if len(secret) < 16:
        raise UsageError(f"{path}: a shared secret needs at least 16 bytes")
    return secret


class Client:
    def __init__(self, url: str, secret: bytes | str | None = None, timeout: float = 0.5, retries: int = 4,
                 secret_file: str | os.PathLike | None = None) -> None:
        host, port = parse_url(url)
        try:
            self.address = (socket.gethostbyname(host), port)
        except OSError as error:
            raise UsageError(f"{url!r}: cannot resolve {host!r} ({error.strerror or error}; IPv4 only)") from None
        if secret_file is not None:
            secret = read_secret(secret_file)
        self.secret = secret.encode() if isinstance(secret, str) else secret
        self.timeout, self.retries = timeout, retries
        self.session = struct.unpack("<I", os.urandom(4))[0]
        self.sequence = 0
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.socket.bind(("127.0.0.1" if self.address[0].startswith("127.") else "0.0.0.0", 0))
        self._reassembler = protocol.Reassembler(max_pending=4)

    def close(self) -> None:
        self.socket.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the exchange ---------------------------------------------------------------------------

    def call(self, command: str, **args: Any) -> dict[str, Any]:
        """Send one command and return its reply (``ok`` true), retrying lost datagrams."""
        if command not in COMMANDS:
            raise UsageError(f"unknown command {command!r} (known: {', '.join(COMMANDS)})")
        try:
            body = protocol.encode_body(args)
        except (TypeError, ValueError) as error:  # NaN, infinity, an object JSON cannot hold
            raise UsageError(f"{command}: arguments that cannot be sent: {error}") from None
        self.sequence += 1
        number = COMMANDS[command]
        for _attempt in range(self.retries + 1):
            packets = protocol.encode_message(number, self.session, self.sequence, time.monotonic_ns(), body, self.secret)
            try:
                for packet in packets:
                    self.socket.sendto(packet, self.address)
            except OSError as error:
                raise ServerUnreachable(f"cannot send to udp://{self.address[0]}:{self.address[1]}: {error.strerror or error}") from None
            reply = self._await(number, time.monotonic() + self.timeout)
            if reply is not None:
                if not reply.get("ok"):
                    raise CommandRefused(f"{command}: {reply.get('reason', 'refused')}")
                return reply
        hint = " (a server with a shared secret drops packets without the right one)"
        raise ServerUnreachable(f"no reply from udp://{self.address[0]}:{self.address[1]} to {command} "
                                f"after {self.retries + 1} tries of {self.timeout:g} s: is it running?{hint}")

    def _await(self, number: int, deadline: float) -> dict[str, Any] | None:
        while (left := deadline - time.monotonic()) > 0:
            self.socket.settimeout(left)
            try:
                packet, _ = self.socket.recvfrom(65535)
            except TimeoutError:
                return None
            try:
                header, payload = protocol.parse_packet(packet, self.secret)
            except ProtocolError:
                continue
            if not header.is_reply or header.session != self.session:
                continue
            whole = self._reassembler.add(header, payload, time.monotonic())
            if whole is None or whole[0].sequence != self.sequence or whole[0].command != number:
                continue  # a late reply to an earlier try
            return protocol.decode_body(whole[1])
        return None

    # --- commands -------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        return self.call("status")

    def joint_posture(self, side: str, joints: Any, fingers: Any = None, duration: float = 3.0) -> dict[str, Any]:
        return self.call("joint_posture", side=side, joints=np.asarray(joints, float),
                         fingers=None if fingers is None else np.asarray(fingers, float), duration=duration)

    def cartesian_posture(self, side: str, position: Any, quaternion: Any, duration: float = 3.0) -> dict[str, Any]:
        return self.call("cartesian_posture", side=side, position=np.asarray(position, float),
                         quaternion=np.asarray(quaternion, float), duration=duration)

    def hand(self, side: str, fingers: Any, duration: float = 0.5) -> dict[str, Any]:
        return self.call("hand", side=side, fingers=np.asarray(fingers, float), duration=duration)

    def teach_start(self, side: str, teacher: dict[str, Any] | None = None) -> dict[str, Any]:
        """Gravity compensation with recording on (kinesthetic teaching). ``teacher``: a scripted
        person at the robot, ``{waypoints: [{position, quaternion, fingers, duration, dwell}],
        seed, timing_jitter, drift, tremor, total_range}`` (world poses); the teaching then ends
        by itself when the demonstration does (else: ``teach_stop``)."""
        if teacher is None:
            return self.call("teach_start", side=side)
        return self.call("teach_start", side=side, teacher=teacher)

    def teach_stop(self, side: str) -> dict[str, Any]:
        return self.call("teach_stop", side=side)

    def recording(self, number: int, timeout: float = 10.0) -> dict[str, Any]:
        """A finished recording's 1 kHz arrays (time, joint_position, ..., fingers), fetched in
        chunks; waits up to ``timeout`` for it to finish."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                first = self.call("recording", id=number, start=0)
                break
            except CommandRefused:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.02)
        parts = [first["arrays"]]
        start = len(first["arrays"]["time"])
        while start < first["samples"]:
            chunk = self.call("recording", id=number, start=start)["arrays"]
            parts.append(chunk)
            start += len(chunk["time"])
        arrays: dict[str, Any] = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
        arrays["side"] = first["side"]
        for name in ("object_names", "state_start", "state_end", "teacher"):
            if name in first:
                arrays[name] = first[name]
        return arrays

    def execute(self, side: str, primitive: Any, goal: Any, duration: float, offset: Any = None,
                finger_offset: Any = None, start_velocity: Any = None, record: bool = True, frame: Any = None,
                held: Any = None) -> dict[str, Any]:
        """Run a learned primitive (a PoseDMP with the 15 fingers) from where the arm is to
        ``goal`` (position 3, quaternion 4 wxyz, fingers 15) plus the offsets, in ``duration``;
        ``frame`` (7): the rigid motion that carries the scene to where the step was taught
        (``path: frame``); ``held`` (7): a held tool's pose in the TCP's frame, when the primitive
        and the goal are that tool's (``tool:``)."""
        kind, parameters, arrays = to_parts(primitive)
        args: dict[str, Any] = {"side": side, "primitive": {"kind": kind, "parameters": parameters, "arrays": arrays},
                                "goal": np.asarray(goal, float), "duration": duration, "record": record}
        for name, value in (("offset", offset), ("finger_offset", finger_offset), ("start_velocity", start_velocity), ("frame", frame),
                            ("held", held)):
            if value is not None:
                args[name] = np.asarray(value, float)
        return self.call("execute", **args)

    def state(self) -> dict[str, Any]:
        """The simulator's whole state (``state``, ``ctrl``, ``finger_targets``, ``time``), read
        between two ticks."""
        return self.call("state")

    def stream(self, side: str, position: Any, quaternion: Any) -> dict[str, Any]:
        """Hold this target now; it must be refreshed within the server's stream timeout."""
        return self.call("stream", side=side, position=np.asarray(position, float), quaternion=np.asarray(quaternion, float))

    def stop(self, side: str | None = None) -> dict[str, Any]:
        return self.call("stop", side=side)

    def reset(self, placements: dict[str, Any] | None = None) -> dict[str, Any]:
        """The scene as the server started it, free bodies placed at [x, y, z, qw, qx, qy, qz]."""
        return self.call("reset", placements={k: np.asarray(v, float) for k, v in (placements or {}).items()})

    def wait(self, side: str, command_id: int | None = None, timeout: float = 60.0, poll: float = 0.02) -> dict[str, Any]:
        """Poll until the arm is idle (after ``command_id`` started, when given); returns the status."""
        deadline = time.monotonic() + timeout
        while True:
            status = self.status()
            arm = status["arms"][side]
            started = command_id is None or (arm["command_id"] is not None and arm["command_id"] >= command_id)
            if started and arm["command"] == "idle":
                return status
            if time.monotonic() > deadline:
                raise ServerUnreachable(f"the {side} arm did not finish within {timeout:g} s (it is {arm['command']})")
            time.sleep(poll)
