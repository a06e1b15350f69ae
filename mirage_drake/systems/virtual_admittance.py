"""VirtualAdmittance: the paper's virtual admittance with attractive potential fields."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from mirage_drake.scenario import AdmittanceConfig, Scenario


def attraction_force(p_robot: np.ndarray, p_objects: np.ndarray, gain: float,
                     min_distance: float) -> np.ndarray:
    """The summed APF force (N) pulling the TCP at ``p_robot`` toward every object.

    The paper names the force attractive but writes k_i (P_r - P_oi) / |P_r - P_oi|^2, which
    points from the object to the robot (repulsion). The text and the study describe
    attraction, so the sign here is the attractive one: F_i = k_i (P_oi - P_r) / r^2, of
    magnitude k_i / r. Its 1/r growth is bounded: within ``min_distance`` the force falls
    linearly to zero at the object, F_i = k_i (P_oi - P_r) / min_distance^2, which meets the
    1/r law at r = min_distance, never exceeds k_i / min_distance, and does not chatter.
    """
    # Scalar Python, not numpy: with a handful of objects, numpy's per-call cost is most of it.
    px, py, pz = (float(v) for v in np.ravel(p_robot))
    rows = np.asarray(p_objects, dtype=float).reshape(-1, 3).tolist()
    return np.array(_AttractionForce(px, py, pz, rows, gain, min_distance))


def _AttractionForce(px: float, py: float, pz: float, objects: list[list[float]], gain: float,
                     min_distance: float) -> list[float]:
    """``attraction_force`` on floats (the admittance's tick works with them)."""
    fx = fy = fz = 0.0
    for ox, oy, oz in objects:
        dx, dy, dz = ox - px, oy - py, oz - pz
        r = max(math.sqrt(dx * dx + dy * dy + dz * dz), min_distance)
        scale = gain / (r * r)
        fx += scale * dx
        fy += scale * dy
        fz += scale * dz
    return [fx, fy, fz]


def backward_euler_matrices(mass: float, damping: float, stiffness: float, dt: float):
    """The discrete update [e, e'](k+1) = Phi [e, e'](k) + Gamma F of M e'' + C e' + K e = F.

    Backward (implicit) Euler: stable for any positive M, C, K and step, so the admittance
    stays stable whatever gains a user picks.
    """
    denominator = mass + damping * dt + stiffness * dt * dt
    # e'(k+1) = (M e'(k) - K dt e(k) + dt F) / (M + C dt + K dt^2); e(k+1) = e(k) + dt e'(k+1).
    a_v = np.array([-stiffness * dt, mass]) / denominator
    Phi = np.array([[1 + dt * a_v[0], dt * a_v[1]], a_v])
    Gamma = np.array([dt * dt, dt]) / denominator
    return Phi, Gamma


def admittance_step(e: list[float], e_dot: list[float], force: list[float], Phi, Gamma,
                    max_offset: float) -> tuple[list[float], list[float]]:
    """One step of ``backward_euler_matrices``' update per axis, then the cap |e| <=
    ``max_offset`` (at the cap, no motion outward).

    Plain Python floats, every product and sum in a fixed order: IEEE doubles round the same on
    every CPU. A numpy matrix product would go through BLAS, whose kernel the CPU picks at run
    time (with or without fused multiply-adds, other blockings), so the last bit, and after
    minutes of closed loop a grasp, would depend on the machine.
    """
    (p00, p01), (p10, p11) = ((float(v) for v in row) for row in Phi)
    g0, g1 = (float(v) for v in Gamma)
    e_next = [p00 * ei + p01 * vi + g0 * fi for ei, vi, fi in zip(e, e_dot, force, strict=True)]
    e_dot_next = [p10 * ei + p11 * vi + g1 * fi for ei, vi, fi in zip(e, e_dot, force, strict=True)]
    norm = math.sqrt(e_next[0] * e_next[0] + e_next[1] * e_next[1] + e_next[2] * e_next[2])
    if norm > max_offset:  # Cap the pull; stop moving outward at the cap.
        e_next = [v * (max_offset / norm) for v in e_next]
        u = [v / max_offset for v in e_next]
        outward = max(0.0, e_dot_next[0] * u[0] + e_dot_next[1] * u[1] + e_dot_next[2] * u[2])
        e_dot_next = [v - outward * ui for v, ui in zip(e_dot_next, u, strict=True)]
    return e_next, e_dot_next


class VirtualAdmittance(LeafSystem):
    """M e'' + C e' + K e = F_APF, with e = x_r - x_d, on the TCP position (per axis).

    Each period the pull e is advanced by backward Euler under the attraction of every object
    at the current commanded position x_r = x_d + e; |e| is capped at ``max_offset``. The
    paper activates the admittance "when the operator manipulates": it acts only while
    ``clutch_engaged`` is 1 (the operator drives). Released, e holds still and its rate is
    zeroed, so the commanded pose stands still (no pull at rest, no drift when the cubes are
    re-placed) and engaging again continues from it without a jump. While ``paused`` is 1
    (a supervised grasp runs, or a real arm is halted) e is held at zero, so x_r = x_d and
    control returns without a jump. With VA off the diagram leaves this system out: x_r = x_d.
    The orientation passes through.

    Ports:
        input ``X_RT_desired`` (RigidTransform, x_d), ``objects_positions`` ((n, 3) array, m),
            ``paused`` (1), ``clutch_engaged`` (1; optional: unconnected, the operator
            counts as driving).
        output ``X_RT_commanded`` (RigidTransform, x_r; direct feedthrough of x_d plus the
            state e), ``force`` (3, N: the APF force at x_r), ``offset`` (3, m: e).
    """

    def __init__(self, config: AdmittanceConfig | None = None, *,
                 period: float = Scenario.time_step):
        """``config``: M, C, K, the gains k_i, the minimum distance and the cap (the
        scenario's ``teleop.admittance``; None: its defaults); ``period``: the control period
        (s, the scenario's ``time_step``)."""
        super().__init__()
        config = config or AdmittanceConfig()
        self._gain, self._min_distance = config.attraction_gain, config.min_distance
        self._max_offset = config.max_offset
        self._Phi, self._Gamma = backward_euler_matrices(config.mass, config.damping,
                                                         config.stiffness, period)
        self._desired_port = self.DeclareAbstractInputPort(
            "X_RT_desired", AbstractValue.Make(RigidTransform()))
        self._objects_port = self.DeclareAbstractInputPort(
            "objects_positions", AbstractValue.Make(np.zeros((0, 3))))
        self._paused_port = self.DeclareVectorInputPort("paused", 1)
        self._clutch_port = self.DeclareVectorInputPort("clutch_engaged", 1)
        self._state = self.DeclareDiscreteState(6)  # [e (3), e' (3)]
        # Unrestricted, as every System of the chain (see PositionServo): one pass per tick.
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        self.DeclareAbstractOutputPort(
            "X_RT_commanded", lambda: AbstractValue.Make(RigidTransform()), self._CalcCommanded)
        self.DeclareVectorOutputPort("force", 3, self._CalcForce)
        self.DeclareVectorOutputPort(
            "offset", 3, lambda c, o: o.SetFromVector(c.get_discrete_state(self._state)
                                                      .get_value()[:3]),
            prerequisites_of_calc={self.xd_ticket()})

    def _force(self, context, e: list[float]) -> list[float]:
        """The APF force at x_r = x_d + e (zero if it is not finite)."""
        x, y, z = self._desired_port.Eval(context).translation().tolist()
        objects = self._objects_port.Eval(context)
        objects = (objects if objects.ndim == 2 else np.reshape(objects, (-1, 3))).tolist()
        if not math.isfinite(sum(map(sum, objects))):  # A lost object pulls nothing.
            objects = [row for row in objects if all(map(math.isfinite, row))]
        F = _AttractionForce(x + e[0], y + e[1], z + e[2], objects, self._gain,
                             self._min_distance)
        return F if all(map(math.isfinite, F)) else [0.0, 0.0, 0.0]

    def _Update(self, context, state) -> None:
        x = context.get_discrete_state(self._state).get_value()
        if self._paused_port.Eval(context)[0] > 0.5:
            state.get_mutable_discrete_state(self._state).SetZero()
            return
        e = x[:3]
        clutch = self._clutch_port
        if clutch.HasValue(context) and clutch.Eval(context)[0] < 0.5:
            # The operator is not driving: the pull holds still where it is.
            state.get_mutable_discrete_state(self._state).SetFromVector(
                np.concatenate([e, np.zeros(3)]))
            return
        e = e.tolist()
        e_next, e_dot_next = admittance_step(e, x[3:].tolist(), self._force(context, e),
                                             self._Phi, self._Gamma, self._max_offset)
        state.get_mutable_discrete_state(self._state).SetFromVector(e_next + e_dot_next)

    def _CalcCommanded(self, context, output) -> None:
        X_d = self._desired_port.Eval(context)
        e = context.get_discrete_state(self._state).get_value()[:3]
        output.set_value(RigidTransform(X_d.rotation(), X_d.translation() + e))

    def _CalcForce(self, context, output: BasicVector) -> None:
        e = context.get_discrete_state(self._state).get_value()[:3].tolist()
        output.SetFromVector(np.array(self._force(context, e)))
