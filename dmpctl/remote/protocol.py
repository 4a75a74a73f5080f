"""The wire protocol of ``dmpctl serve``: versioned UDP datagrams, as the paper's SL_robcom.

Everything here is pure Python and numpy (no socket, no simulator): encoding a message into
packets, checking a packet, reassembling a message. ``docs/protocol.md`` is the reference a
client in another language is written from; the constants below are its numbers.

A message is a command (client to server) or a reply (server to client). Its body is::

    u32 json_length | JSON (UTF-8) | the arrays' bytes, one after the other

The JSON holds the command's arguments; an argument that is an array is written in the JSON as
``{"$array": i, "shape": [...]}`` and its values are the i-th block of little-endian float64
after the JSON. A body longer than :data:`MAX_PAYLOAD` is split into packets; each packet is::

    header (HEADER_SIZE bytes) | payload (payload_length bytes) | HMAC-SHA256 tag (32 bytes, if flagged)

Header, little-endian (struct format :data:`HEADER_FORMAT`): magic ``b"DMPC"``, version (u8),
flags (u8: 1 = authenticated, 2 = reply), command id (u16), session (u32: the client's random
id), sequence number (u32: per session, increasing), timestamp (u64: the sender's monotonic
clock, ns), message length (u32: the whole body), packet index and packet count (u16 each),
payload length (u16), reserved (u16, zero), CRC-32 of the header (with this field zero) and the
payload (u32). The tag, when the server has a shared secret, is HMAC-SHA256 over the header and
payload with that secret.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MAGIC = b"DMPC"
VERSION = 1
HEADER_FORMAT = "<4sBBHIIQIHHHHI"
HEADER_SIZE = struct.calcsize(HEADER_FORMAT)  # 40
_CRC_OFFSET = HEADER_SIZE - 4
TAG_SIZE = 32
#: Body bytes per packet: a datagram of at most 1,272 bytes crosses any Ethernet path unfragmented.
MAX_PAYLOAD = 1200
#: Largest message (a recording is fetched in chunks well below it).
MAX_MESSAGE = 1 << 20
MAX_PACKETS = math.ceil(MAX_MESSAGE / MAX_PAYLOAD)
MAX_ARRAYS = 64

FLAG_AUTHENTICATED = 1
FLAG_REPLY = 2

#: Command ids (a reply carries its command's id and sequence number).
COMMANDS: dict[str, int] = {
    "status": 1,
    "joint_posture": 2,
    "cartesian_posture": 3,
    "hand": 4,
    "teach_start": 5,
    "teach_stop": 6,
    "recording": 7,
    "execute": 8,
    "stop": 9,
    "reset": 10,
    "stream": 11,
    "state": 12,
}
COMMAND_NAMES = {number: name for name, number in COMMANDS.items()}


class ProtocolError(ValueError):
    """A packet or message that does not follow the protocol; ``reason`` is the counter it goes to."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Header:
    command: int
    session: int
    sequence: int
    timestamp_ns: int
    message_length: int
    packet_index: int
    packet_count: int
    payload_length: int
    flags: int = 0

    @property
    def is_reply(self) -> bool:
        return bool(self.flags & FLAG_REPLY)


# --------------------------------------------------------------------------------------------
# Bodies


def encode_body(args: dict[str, Any]) -> bytes:
    """``args`` (JSON values and numpy arrays, nested) as a message body."""
    blocks: list[bytes] = []

    def lift(value: Any) -> Any:
        if isinstance(value, np.ndarray):
            array = np.ascontiguousarray(value, dtype="<f8")
            blocks.append(array.tobytes())
            return {"$array": len(blocks) - 1, "shape": list(array.shape)}
        if isinstance(value, dict):
            return {str(k): lift(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [lift(v) for v in value]
        if isinstance(value, (np.floating, np.integer)):
            return value.item()
        return value

    text = json.dumps(lift(args), allow_nan=False, separators=(",", ":")).encode()
    return struct.pack("<I", len(text)) + text + b"".join(blocks)


def decode_body(body: bytes) -> dict[str, Any]:
    """The arguments of a body (arrays as float64 numpy arrays); malformed bodies raise
    :class:`ProtocolError` ("malformed")."""
    if len(body) < 4:
        raise ProtocolError("malformed", "a body shorter than its length field")
    (length,) = struct.unpack_from("<I", body)
    if length > len(body) - 4:
        raise ProtocolError("malformed", f"the JSON's length {length} exceeds the body")
    try:
        tree = json.loads(body[4:4 + length].decode())
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise ProtocolError("malformed", f"the JSON: {error}") from None
    if not isinstance(tree, dict):
        raise ProtocolError("malformed", "the JSON is not an object")
    data = memoryview(body)[4 + length:]
    references: list[tuple[int, tuple[int, ...]]] = []

    def find(value: Any, depth: int = 0) -> None:
        if depth > 16:
            raise ProtocolError("malformed", "nested deeper than 16 levels")
        if isinstance(value, dict):
            if "$array" in value:
                index, shape = value.get("$array"), value.get("shape")
                if (not isinstance(index, int) or not isinstance(shape, list) or len(shape) > 4
                        or not all(isinstance(n, int) and 0 <= n <= MAX_MESSAGE // 8 for n in shape)):
                    raise ProtocolError("malformed", f"an array reference {value!r}")
                references.append((index, tuple(shape)))
                return
            for v in value.values():
                find(v, depth + 1)
        elif isinstance(value, list):
            for v in value:
                find(v, depth + 1)

    find(tree)
    if len(references) > MAX_ARRAYS or sorted(i for i, _ in references) != list(range(len(references))):
        raise ProtocolError("malformed", "the array references are not 0..n-1, each once")
    arrays: dict[int, np.ndarray] = {}
    offset = 0
    for index, shape in sorted(references):
        size = 8 * math.prod(shape)
        if offset + size > len(data):
            raise ProtocolError("malformed", f"array {index} runs past the body")
        arrays[index] = np.frombuffer(data[offset:offset + size], dtype="<f8").reshape(shape).astype(np.float64)
        offset += size
    if offset != len(data):
        raise ProtocolError("malformed", f"{len(data) - offset} bytes after the arrays")

    def lower(value: Any) -> Any:
        if isinstance(value, dict):
            if "$array" in value:
                return arrays[value["$array"]]
            return {k: lower(v) for k, v in value.items()}
        if isinstance(value, list):
            return [lower(v) for v in value]
        return value

    return lower(tree)


# --------------------------------------------------------------------------------------------
# Packets


def encode_message(command: int, session: int, sequence: int, timestamp_ns: int, body: bytes,
                   secret: bytes | None = None, reply: bool = False) -> list[bytes]:
    """The datagrams of one message."""
    if len(body) > MAX_MESSAGE:
        raise ValueError(f"a message of {len(body)} bytes is larger than {MAX_MESSAGE}")
    count = max(1, math.ceil(len(body) / MAX_PAYLOAD))
    flags = (FLAG_AUTHENTICATED if secret else 0) | (FLAG_REPLY if reply else 0)
    packets = []
    for index in range(count):
        payload = body[index * MAX_PAYLOAD:(index + 1) * MAX_PAYLOAD]
        header = struct.pack(HEADER_FORMAT, MAGIC, VERSION, flags, command, session & 0xFFFFFFFF,
                             sequence & 0xFFFFFFFF, timestamp_ns & 0xFFFFFFFFFFFFFFFF, len(body), index, count,
                             len(payload), 0, 0)
        crc = zlib.crc32(payload, zlib.crc32(header))
        packet = header[:_CRC_OFFSET] + struct.pack("<I", crc) + payload
        if secret:
            packet += hmac.new(secret, packet, hashlib.sha256).digest()
        packets.append(packet)
    return packets


def parse_packet(packet: bytes, secret: bytes | None = None) -> tuple[Header, bytes]:
    """The header and payload of one datagram, every field checked; raises :class:`ProtocolError`
    whose ``reason`` is one of: short, magic, version, length, checksum, unauthenticated."""
    if len(packet) < HEADER_SIZE:
        raise ProtocolError("short", f"{len(packet)} bytes")
    magic, version, flags, command, session, sequence, timestamp, length, index, count, payload_length, reserved, crc = (
        struct.unpack_from(HEADER_FORMAT, packet))
    if magic != MAGIC:
        raise ProtocolError("magic")
    if version != VERSION:
        raise ProtocolError("version", f"version {version}, this server speaks {VERSION}")
    tag = TAG_SIZE if flags & FLAG_AUTHENTICATED else 0
    if (payload_length > MAX_PAYLOAD or len(packet) != HEADER_SIZE + payload_length + tag or length > MAX_MESSAGE
            or count == 0 or count > MAX_PACKETS or index >= count or reserved != 0
            or count != max(1, math.ceil(length / MAX_PAYLOAD))
            or payload_length != min(MAX_PAYLOAD, length - index * MAX_PAYLOAD)):
        raise ProtocolError("length")
    signed = packet[:HEADER_SIZE + payload_length]
    zeroed = signed[:_CRC_OFFSET] + b"\0\0\0\0"
    if zlib.crc32(signed[HEADER_SIZE:], zlib.crc32(zeroed)) != crc:
        raise ProtocolError("checksum")
    if secret is not None and (not tag or not hmac.compare_digest(hmac.new(secret, signed, hashlib.sha256).digest(), packet[-TAG_SIZE:])):
        raise ProtocolError("unauthenticated")
    header = Header(command, session, sequence, timestamp, length, index, count, payload_length, flags)
    return header, signed[HEADER_SIZE:]


@dataclass
class _Partial:
    header: Header
    parts: dict[int, bytes] = field(default_factory=dict)
    first_seen: float = 0.0


class Reassembler:
    """Collects the packets of messages (any order) until each is whole.

    Bounded: at most ``max_pending`` messages in assembly (the oldest is dropped to make room), a
    message not whole within ``timeout`` seconds is dropped; packets whose header disagrees with
    their message's are dropped. ``dropped`` counts by reason."""

    def __init__(self, max_pending: int = 32, timeout: float = 2.0) -> None:
        self.max_pending, self.timeout = max_pending, timeout
        self._pending: dict[tuple[int, int, int], _Partial] = {}
        self.dropped: dict[str, int] = {}

    def _drop(self, reason: str, n: int = 1) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + n

    def add(self, header: Header, payload: bytes, now: float) -> tuple[Header, bytes] | None:
        """The whole message (its first packet's header, the body) once its last packet came."""
        self.expire(now)
        if header.packet_count == 1:
            return header, payload
        key = (header.session, header.sequence, header.flags & FLAG_REPLY)
        partial = self._pending.get(key)
        if partial is None:
            if len(self._pending) >= self.max_pending:
                oldest = min(self._pending, key=lambda k: self._pending[k].first_seen)
                del self._pending[oldest]
                self._drop("evicted")
            partial = self._pending[key] = _Partial(header, first_seen=now)
        elif (partial.header.command, partial.header.message_length, partial.header.packet_count) != (
                header.command, header.message_length, header.packet_count):
            self._drop("inconsistent")
            return None
        if header.packet_index in partial.parts:
            self._drop("duplicate_packet")
            return None
        partial.parts[header.packet_index] = payload
        if len(partial.parts) < header.packet_count:
            return None
        del self._pending[key]
        body = b"".join(partial.parts[i] for i in range(header.packet_count))
        return partial.header, body

    def expire(self, now: float) -> None:
        stale = [k for k, p in self._pending.items() if now - p.first_seen > self.timeout]
        for key in stale:
            del self._pending[key]
        if stale:
            self._drop("incomplete", len(stale))

    @property
    def pending(self) -> int:
        return len(self._pending)
