"""How the operator sees the gripper relative to the target from one standing position.

From the eye at ``e`` the target lies along the unit viewing ray ``u`` at distance ``D``. An
offset ``r`` between two nearby things (the gripper and the cube) splits into a part across the
ray, judged from the image (an angular error times D), and a part along it, the depth interval,
which VR compresses and judges noisily:

    r' = r + depth_bias * (r . u) u + depth_error * D * u + D (tan a1 e1 + tan a2 e2)

with e1, e2 unit vectors across the ray. This anisotropy is the parallax the paper's
participants report: aligning the TCP "above" the cube by eye leaves it off along the line of
sight (toward the operator when depth is compressed), the more so the higher above the cube
and the steeper the view. A uniform misjudgement of all distances (a scale about the eye) would
not do that: it scales the whole scene, and "above" stays above.

Everything here is pure numpy (frame-agnostic: use any right-handed frame, e.g. the robot's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirage_drake.operator_model.vector3 import Cross3


def ViewingRay(eye: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, float]:
    """The unit direction from ``eye`` to ``point`` and the distance (m)."""
    v = np.asarray(point, dtype=float) - np.asarray(eye, dtype=float)
    distance = float(np.linalg.norm(v))
    if distance < 1e-9:
        raise ValueError("The viewed point coincides with the eye.")
    return v / distance, distance


def AcrossRayBasis(u: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """Two unit vectors across the ray ``u`` (rows): the one perpendicular to ``up`` (default
    z) first, then the other one."""
    e1 = Cross3(u, [0.0, 0.0, 1.0] if up is None else up)
    if np.linalg.norm(e1) < 1e-9:  # Looking straight up or down.
        e1 = Cross3(u, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = Cross3(e1, u)
    return np.stack([e1, e2 / np.linalg.norm(e2)])


@dataclass(frozen=True)
class PerceptionDraw:
    """The random part of one look: a depth error (fraction of the distance) and two
    angular errors across the ray (rad)."""

    depth_error: float = 0.0
    lateral_angles: tuple[float, float] = (0.0, 0.0)


def SamplePerceptionDraw(
    rng: np.random.Generator,
    *,
    depth_noise: float,
    lateral_noise_deg: float,
    persistence: float = 0.0,
    persistent: np.ndarray | None = None,
) -> PerceptionDraw:
    """Draws one look's errors; ``persistent`` (3 standard normals, fixed for an attempt)
    carries the fraction ``persistence`` of the variance, a fresh draw the rest."""
    fresh = rng.standard_normal(3)
    if persistent is None:
        z = fresh
    else:
        z = np.sqrt(persistence) * np.asarray(persistent) + np.sqrt(1 - persistence) * fresh
    lateral = np.deg2rad(lateral_noise_deg) * z[1:]
    return PerceptionDraw(
        depth_error=float(depth_noise * z[0]), lateral_angles=(float(lateral[0]), float(lateral[1]))
    )


def PerceiveOffset(
    offset: np.ndarray,
    ray: np.ndarray,
    distance: float,
    *,
    depth_bias: float,
    draw: PerceptionDraw = PerceptionDraw(),
) -> np.ndarray:
    """The perceived version of ``offset`` (m) between two things seen along ``ray``.

    Args:
        offset: The true offset (m), e.g. TCP minus the grasp point.
        ray: Unit viewing ray from the eye to the target.
        distance: The viewing distance to the target (m).
        depth_bias: Fractional misjudgement of the depth interval (negative = compressed).
        draw: The random errors of this look.

    Returns:
        The offset as the operator believes it is (m).
    """
    offset = np.asarray(offset, dtype=float)
    u = np.asarray(ray, dtype=float)
    e = AcrossRayBasis(u)
    along = float(offset @ u)
    a1, a2 = draw.lateral_angles
    return (
        offset
        + (depth_bias * along + draw.depth_error * distance) * u
        + distance * (np.tan(a1) * e[0] + np.tan(a2) * e[1])
    )


def PerceivedAlignmentError(
    tcp: np.ndarray,
    grasp_point: np.ndarray,
    target: np.ndarray,
    eye: np.ndarray,
    *,
    pre_grasp_height: float,
    depth_bias: float,
    draw: PerceptionDraw = PerceptionDraw(),
) -> np.ndarray:
    """The TCP displacement (m, robot frame) the operator believes brings the TCP to
    ``pre_grasp_height`` (table z = 0) straight above ``grasp_point``.

    Args:
        tcp: The TCP (pinch point) position.
        grasp_point: Where the vertical grasp would meet the target (its x, y; the grasp z).
        target: The target's centre, which the operator looks at (defines the viewing ray).
        eye: The eye position.
    """
    ray, distance = ViewingRay(eye, target)
    grasp_point = np.asarray(grasp_point, dtype=float)
    wanted = np.array([0.0, 0.0, pre_grasp_height - grasp_point[2]])
    seen = PerceiveOffset(
        np.asarray(tcp, dtype=float) - grasp_point, ray, distance, depth_bias=depth_bias, draw=draw
    )
    return wanted - seen


def ParallaxEndpoint(
    grasp_point: np.ndarray,
    target: np.ndarray,
    eye: np.ndarray,
    *,
    tcp_height: float,
    depth_bias: float,
) -> np.ndarray:
    """Where a noise-free operator with ``depth_bias`` ends when correcting in the table plane
    at ``tcp_height`` (m above the table): the TCP whose perceived horizontal offset from the
    grasp point is zero (the fixed point of the corrections).

    With r = (x m_hat, h) the offset from the grasp point (m_hat the horizontal direction of
    the ray, m its length, u_z its vertical part), the horizontal part of r + b (r . u) u
    vanishes at x = -b h u_z m / (1 + b m^2): toward the operator for a compressed depth
    (b < 0) and a downward view (u_z < 0).
    """
    ray, _ = ViewingRay(eye, target)
    grasp_point = np.asarray(grasp_point, dtype=float)
    h = tcp_height - grasp_point[2]
    m = float(np.linalg.norm(ray[:2]))
    x = -depth_bias * h * ray[2] * m / (1 + depth_bias * m * m)
    return np.array([grasp_point[0], grasp_point[1], tcp_height]) + x * np.append(ray[:2] / m, 0.0)
