"""Input checks shared by the primitives: bad demonstrations are refused with a clear message."""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

# A jump must also stand out from the neighbouring steps and from the noise by these factors.
_JUMP_NEIGHBOUR_RATIO = 1.5
_JUMP_NOISE_SIGMAS = 8.0


class DemonstrationWarning(UserWarning):
    """A demonstration was accepted although it looks wrong (e.g. ``allow_jumps=True``)."""


def as_demo(t: ArrayLike, y: ArrayLike, min_samples: int, what: str = "Y") -> tuple[NDArray, NDArray]:
    """Validated float copies ``t`` (n,) and ``y`` (n, D) of a demonstration."""
    t = np.ascontiguousarray(t, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t must have shape (n,), got {t.shape}")
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2:
        raise ValueError(f"{what} must have shape (n, D), got {y.shape}")
    if y.shape[0] != t.shape[0]:
        raise ValueError(f"shape mismatch: t has {t.shape[0]} samples but {what} has {y.shape[0]} (shape {y.shape})")
    if y.shape[1] == 0:
        raise ValueError(f"{what} has no dimensions (shape {y.shape})")
    if t.shape[0] < min_samples:
        raise ValueError(f"too few samples: {t.shape[0]}, need at least {min_samples} for this number of basis functions")
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        raise ValueError(f"t has NaN or inf at sample {int(np.argmax(bad_t))}")
    if not np.isfinite(y).all():
        bad_y = ~np.isfinite(y)
        row, col = np.argwhere(bad_y)[0]
        raise ValueError(f"{what} has NaN or inf at sample {row}, dimension {col} ({int(bad_y.sum())} bad values)")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise ValueError(
            f"t must be strictly increasing: t[{k}] = {t[k]:.6g} s, t[{k + 1}] = {t[k + 1]:.6g} s"
        )
    return t, y


def find_jumps(t: NDArray, y: NDArray, max_jump_speed: float) -> NDArray[np.int64]:
    """Sample steps ``k -> k+1`` that no arm makes in one sample: rows ``(k, dimension)``.

    A step is a jump when its displacement differs from the median of the four neighbouring
    steps by more than ``max_jump_speed * dt`` (a sudden change of velocity, in the data's
    units per second), by more than 1.5 times that median (so that a start, a stop or a bounce
    is no jump) and by more than 8 robust standard deviations of the noise.
    """
    n = len(t)
    if n < 6:
        return np.empty((0, 2), dtype=np.int64)
    dt = np.diff(t)
    # Cheap screen: a jump at step k changes the step twice (k-1 -> k and k -> k+1) by about
    # its size; only the (step, dimension) pairs that pass it get the robust test below.
    # The second difference is built in place in one temporary (large temporaries cost more
    # than the arithmetic here).
    change = y[2:] - y[1:-1]
    change -= y[1:-1]
    change += y[:-2]
    np.abs(change, out=change)
    stride = max(1, len(change) // 1000)
    noise = np.median(change[::stride], axis=0) / 0.6745 / np.sqrt(2.0)
    floor = np.maximum(0.5 * max_jump_speed * dt.min(), 5.0 * noise)
    n_dims = y.shape[1]
    flagged = np.flatnonzero(change > floor)  # row-major codes row * n_dims + dim
    if len(flagged) == 0:
        return np.empty((0, 2), dtype=np.int64)
    m = n - 1  # number of steps
    codes = np.unique(np.concatenate((flagged, flagged + n_dims)))
    rows, dims = np.divmod(codes, n_dims)
    # neighbours k-2, k-1, k+1, k+2, shifted inwards at the ends
    near = rows[:, None] + np.array([-2, -1, 1, 2])
    near = np.where(near < 0, near + 5, near)
    near = np.where(near >= m, near - 5, near)
    near = np.clip(near, 0, m - 1)
    column = dims[:, None]
    neighbours = np.sort(y[near + 1, column] - y[near, column], axis=1)
    local = 0.5 * (neighbours[:, 1] + neighbours[:, 2])
    sizes = np.sort(np.abs(neighbours), axis=1)
    neighbour_size = 0.5 * (sizes[:, 1] + sizes[:, 2])
    deviation = np.abs(y[rows + 1, dims] - y[rows, dims] - local)
    threshold = np.maximum(max_jump_speed * dt[rows], _JUMP_NEIGHBOUR_RATIO * neighbour_size)
    threshold = np.maximum(threshold, _JUMP_NOISE_SIGMAS * noise[dims])
    hit = deviation > threshold
    return np.stack((rows[hit], dims[hit]), axis=1)


def check_jumps(t: NDArray, y: NDArray, max_jump_speed: float, allow_jumps: bool, what: str = "Y") -> None:
    """Refuse (or, with ``allow_jumps``, warn about) discontinuities, naming their samples."""
    if max_jump_speed is None or not np.isfinite(max_jump_speed):
        return
    if max_jump_speed <= 0:
        raise ValueError(f"max_jump_speed must be positive, got {max_jump_speed}")
    jumps = find_jumps(t, y, max_jump_speed)
    if len(jumps) == 0:
        return
    samples = np.unique(jumps[:, 0])
    parts = []
    for k in samples[:5]:
        dims = jumps[jumps[:, 0] == k, 1]
        size = np.abs(y[k + 1, dims] - y[k, dims]).max()
        label = "dimension" if len(dims) == 1 else "dimensions"
        parts.append(f"between samples {k} and {k + 1} (t = {t[k]:.4g} s, {label} {', '.join(map(str, dims))}, largest step {size:.4g})")
    more = f" and {len(samples) - 5} more" if len(samples) > 5 else ""
    message = (
        f"{what} has {len(samples)} discontinuit{'y' if len(samples) == 1 else 'ies'} no arm makes in one sample: "
        + "; ".join(parts)
        + more
        + f" (velocity change above max_jump_speed = {max_jump_speed:g} units/s)"
    )
    if allow_jumps:
        warnings.warn(message + "; fitted anyway because allow_jumps=True", DemonstrationWarning, stacklevel=3)
        return
    raise ValueError(message + ". Clean the recording, or pass allow_jumps=True to fit it anyway (it then warns).")


def end_estimates(t: NDArray, y: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(y_start, v_start, y_end, v_end)`` from local cubic fits over each end (2 % of the samples).

    Noise on the first and last sample must not become the primitive's start or goal, and
    one-sided raw differences of noisy ends must not become its velocities.
    """
    n = len(t)
    window = int(min(n, max(7, n // 50)))
    deg = 3 if window >= 7 else 1
    out: list[NDArray] = []
    for sl, t_ref in ((slice(0, window), t[0]), (slice(n - window, n), t[-1])):
        tau = t[sl] - t_ref
        scale = max(np.abs(tau).max(), 1e-300)
        vander = np.vander(tau / scale, deg + 1, increasing=True)
        coef = np.dot(np.linalg.pinv(vander)[:2], y[sl])
        out.extend((coef[0], coef[1] / scale))
    return out[0], out[1], out[2], out[3]


def as_vector(value: ArrayLike | None, default: NDArray, name: str) -> NDArray:
    """``value`` as a finite float vector shaped like ``default`` (or ``default`` itself)."""
    if value is None:
        return default.copy()
    v = np.array(value, dtype=float)
    if v.ndim == 0 and default.shape == (1,):
        v = v.reshape(1)
    if v.shape != default.shape:
        raise ValueError(f"{name} must have shape {default.shape}, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} has NaN or inf: {v}")
    return v


def positive(value: float, name: str) -> float:
    """A finite positive float, or a ValueError naming the parameter."""
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return v
