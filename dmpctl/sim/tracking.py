"""Motion capture of the task's objects, as the paper's OptiTrack: poses from the simulation
sampled at a capture rate, delivered after a latency, with optional Gaussian noise (seeded).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class TrackedPose:
    """A captured pose: when it was captured, position (3,), unit quaternion (4,) wxyz."""

    time: float
    position: np.ndarray
    quaternion: np.ndarray


@dataclass
class MotionCaptureSettings:
    rate: float = 120.0  # Hz, frames per second
    latency: float = 0.0  # s, from capture to delivery
    position_noise: float = 0.0  # m, standard deviation per axis
    orientation_noise: float = 0.0  # rad, standard deviation of a random rotation per axis
    seed: int = 0


class MotionCapture:
    """Call ``capture()`` every tick (it samples only at the capture rate), or only once
    ``data.time`` reaches ``next_capture``; read with ``pose``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData,
                 bodies: tuple[str, ...], settings: MotionCaptureSettings | None = None) -> None:
        self.model, self.data = model, data
        self.settings = settings or MotionCaptureSettings()
        if self.settings.rate <= 0 or self.settings.latency < 0:
            raise ValueError("motion capture needs a positive rate and a non-negative latency")
        self.bodies = tuple(bodies)
        self._ids = np.array([model.body(name).id for name in self.bodies])
        self._xpos, self._xquat = data.xpos, data.xquat  # views made once
        self._rng = np.random.default_rng(self.settings.seed)
        self._period = 1.0 / self.settings.rate
        self.next_capture = -np.inf  #: simulated time of the next frame, s
        depth = int(np.ceil(self.settings.latency / self._period)) + 2
        self._frames: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=depth)

    def reset(self) -> None:
        self._frames.clear()
        self.next_capture = -np.inf

    def capture(self) -> None:
        t = self.data.time
        if t + 1e-9 < self.next_capture:
            return
        self.next_capture = t + self._period
        positions = self._xpos.take(self._ids, 0)  # copies
        quaternions = self._xquat.take(self._ids, 0)
        s = self.settings
        if s.position_noise > 0:
            positions += self._rng.normal(0.0, s.position_noise, positions.shape)
        if s.orientation_noise > 0:
            rotvec = self._rng.normal(0.0, s.orientation_noise, positions.shape)
            quaternions = _rotate(quaternions, rotvec)
        self._frames.append((t, positions, quaternions))

    def pose(self, body: str) -> TrackedPose:
        """The newest frame at least ``latency`` old (the oldest one kept if none is)."""
        if not self._frames:
            self.capture()
        try:
            k = self.bodies.index(body)
        except ValueError:
            raise ValueError(f"{body!r} is not tracked; tracked: {self.bodies}") from None
        now = self.data.time
        chosen = self._frames[0]
        for frame in reversed(self._frames):
            if frame[0] <= now - self.settings.latency + 1e-9:
                chosen = frame
                break
        t, positions, quaternions = chosen
        return TrackedPose(t, positions[k].copy(), quaternions[k].copy())

    def poses(self) -> dict[str, TrackedPose]:
        return {body: self.pose(body) for body in self.bodies}


def _rotate(quaternions: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Left-multiply each quaternion by the rotation exp(rotvec) (world-frame noise)."""
    out = np.empty_like(quaternions)
    dq = np.empty(4)
    for i, (q, r) in enumerate(zip(quaternions, rotvec)):
        mujoco.mju_axisAngle2Quat(dq, r / max(np.linalg.norm(r), 1e-12), np.linalg.norm(r))
        mujoco.mju_mulQuat(out[i], dq, q)
    return out
