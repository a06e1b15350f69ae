"""Hand motion: minimum-jerk submovements, their duration and scatter, tremor and drift.

Pure numpy; frame-agnostic (the simulated operator uses the headset frame).
"""

from __future__ import annotations

import numpy as np

from mirage_drake.operator_model.vector3 import Cross3

MIN_JERK_PEAK_SPEED_FACTOR = 1.875  # v_peak = 1.875 D / T (Flash & Hogan, J Neurosci 1985).


def MinJerkFraction(s: float | np.ndarray) -> float | np.ndarray:
    """The minimum-jerk path fraction 10 s^3 - 15 s^4 + 6 s^5 at normalised time ``s``
    (clipped to [0, 1]): straight, bell-shaped speed, zero velocity and acceleration at the
    ends (Flash & Hogan 1985)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def MinJerkPosition(
    start: np.ndarray, end: np.ndarray, duration: float, t: float | np.ndarray
) -> np.ndarray:
    """Position(s) at time(s) ``t`` since the start of a minimum-jerk move (m)."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    fraction = np.asarray(MinJerkFraction(np.asarray(t, dtype=float) / duration))
    return start + fraction[..., None] * (end - start)


def MinJerkSpeed(distance: float, duration: float, t: float | np.ndarray) -> np.ndarray:
    """Speed (m/s) at time(s) ``t``: D/T * 30 s^2 (1 - s)^2, peak 1.875 D/T at s = 1/2."""
    s = np.clip(np.asarray(t, dtype=float) / duration, 0.0, 1.0)
    return distance / duration * 30 * s**2 * (1 - s) ** 2


def FittsDuration(
    distance: float, width: float, *, intercept: float, slope: float, min_duration: float
) -> float:
    """Fitts' law, Shannon form (MacKenzie 1992): a + b log2(1 + D / W), at least
    ``min_duration`` (s)."""
    index_of_difficulty = np.log2(1.0 + max(distance, 0.0) / max(width, 1e-9))
    return float(max(intercept + slope * index_of_difficulty, min_duration))


def FractionWithinRange(
    start: np.ndarray, displacement: np.ndarray, center: np.ndarray, radius: float
) -> float:
    """The largest s in [0, 1] with start + s * displacement inside the sphere (center,
    radius). A start outside the sphere gives 1 if the whole move ends closer to the centre
    and inside it, else 0 (the hand must re-clutch first)."""
    d = np.asarray(displacement, dtype=float)
    q = np.asarray(start, dtype=float) - np.asarray(center, dtype=float)
    a, b, c = float(d @ d), float(2 * d @ q), float(q @ q - radius**2)
    if a < 1e-18:
        return 1.0
    if c > 0:
        end = q + d
        return 1.0 if end @ end <= radius**2 else 0.0
    s_exit = (-b + np.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)
    return float(min(1.0, max(s_exit, 0.0)))


def ScatterEndpoint(
    displacement: np.ndarray,
    rng: np.random.Generator,
    *,
    extent_error: float,
    direction_error_deg: float,
) -> np.ndarray:
    """The displacement a hand actually makes when it means ``displacement``: an error along
    the movement with std ``extent_error`` * length and errors across it with std
    tan(``direction_error_deg``) * length (elongated along the movement, Gordon, Ghilardi &
    Ghez 1994)."""
    d = np.asarray(displacement, dtype=float)
    length = float(np.linalg.norm(d))
    if length < 1e-12:
        return d.copy()
    along = d / length
    helper = np.array([0.0, 1.0, 0.0]) if abs(along[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    across1 = Cross3(along, helper)
    across1 /= np.linalg.norm(across1)
    across2 = Cross3(along, across1)
    z = rng.standard_normal(3)
    spread = np.tan(np.deg2rad(direction_error_deg)) * length
    return d + extent_error * length * z[0] * along + spread * (z[1] * across1 + z[2] * across2)


class BandLimitedSignal:
    """A smooth random signal: a sum of sinusoids with frequencies spread uniformly over a
    band and random phases, per axis, scaled to a given per-axis RMS.

    It is a deterministic function of time once built from its generator, so a system can
    evaluate it in any event without keeping state.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        rms: float,
        band: tuple[float, float],
        dims: int = 3,
        components: int = 8,
    ):
        low, high = band
        self.frequencies = rng.uniform(low, high, size=(components, dims))  # Hz
        self.phases = rng.uniform(0.0, 2 * np.pi, size=(components, dims))
        # Equal amplitudes a: the RMS of K sinusoids is a sqrt(K / 2).
        self.amplitude = rms * np.sqrt(2.0 / components)
        self.frequencies.setflags(write=False)
        self.phases.setflags(write=False)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(2 * np.pi * self.frequencies * t + self.phases).sum(0)
