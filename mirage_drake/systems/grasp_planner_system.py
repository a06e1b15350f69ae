"""GraspPlannerSystem: the base of the grasp planners, Systems with a ``grasp_target`` output.

The ModeSwitcher evaluates a planner's ``grasp_target`` output once, in its update event at a
grasp request; nothing else in the teleop diagram evaluates it. Drake computes an output port
only when it is evaluated, so a planner that looks at the operator's view renders it only then.

Any System with a ``grasp_target`` output (3, m, base frame; NaN: no answer, the operator keeps
control) is a planner for ``MakeTeleopDiagram(grasp_planner=...)``; input ports it names from
``PLANNER_INPUTS`` are connected for it. Subclassing this class is the short way: name the
inputs, write ``Plan(request)``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgb8U

from mirage_drake.core.errors import MirageError
from mirage_drake.core.grasp_planning import GraspRequest

# The inputs MakeTeleopDiagram connects by name, and what each carries.
PLANNER_INPUTS = {
    "X_RT_measured": "RigidTransform: the measured TCP pose",
    "objects_positions": "(n, 3) object centres (m)",
    "tcp_history": "(T, 3) recent TCP positions, oldest first, at the headset rate",
    "gaze_history": "(T, 12) recent binocular gaze (headset frame), oldest first",
    "camera_image": "ImageRgb8U: the operator's view (rendered when evaluated)",
}
_MODEL_VALUES = {
    "X_RT_measured": RigidTransform,
    "objects_positions": lambda: np.zeros((0, 3)),
    "tcp_history": lambda: np.zeros((0, 3)),
    "gaze_history": lambda: np.zeros((0, 12)),
    "camera_image": ImageRgb8U,
}


class GraspPlannerSystem(LeafSystem):
    """Declares the named ``inputs`` (keys of ``PLANNER_INPUTS``) and the ``grasp_target``
    output, which gathers a ``GraspRequest`` from them and returns ``Plan(request)``.

    Inputs not declared, or declared and left unconnected, leave their request fields empty
    (``camera_image`` None). The image is rendered only if ``Plan`` calls
    ``request.camera_image()``.

    Ports:
        input: those named in ``inputs``.
        output ``grasp_target`` (3, m): the grasp position; NaN for no answer.
    """

    def __init__(self, inputs: tuple[str, ...]):
        super().__init__()
        unknown = [name for name in inputs if name not in PLANNER_INPUTS]
        if unknown:
            raise MirageError(f"Grasp planner inputs {unknown} are not ones the teleop diagram "
                              f"provides; choose from {sorted(PLANNER_INPUTS)}.")
        self._inputs = {name: self.DeclareAbstractInputPort(
            name, AbstractValue.Make(_MODEL_VALUES[name]())) for name in inputs}
        tickets = {self.time_ticket()} | {self.input_port_ticket(port.get_index())
                                          for port in self._inputs.values()}
        self.DeclareVectorOutputPort("grasp_target", 3, self._CalcGraspTarget,
                                     prerequisites_of_calc=tickets)

    def Plan(self, request: GraspRequest) -> np.ndarray:
        """Returns the grasp position (3,), m, base frame; NaN for no answer."""
        raise NotImplementedError(f"{type(self).__name__} must define Plan(request).")

    def _Value(self, context, name: str, empty):
        port = self._inputs.get(name)
        if port is None or not port.HasValue(context):
            return empty
        return port.Eval(context)

    def _CalcGraspTarget(self, context, output) -> None:
        image_port = self._inputs.get("camera_image")
        camera_image = None
        # The context only lives for this call: a request kept by a planner must not hold it
        # (a Python handle on a freed Drake context corrupts later ones), so it is dropped
        # after Plan and camera_image() then says why it cannot render.
        live_context = [context]
        if image_port is not None and image_port.HasValue(context):
            def camera_image():
                if not live_context:
                    raise MirageError("request.camera_image() renders only inside Plan(); "
                                      "keep the image, not the request, to use it later.")
                return np.array(image_port.Eval(live_context[0]).data[:, :, :3])
        request = GraspRequest(
            time=context.get_time(),
            X_RT=RigidTransform(self._Value(context, "X_RT_measured", RigidTransform())),
            objects_positions=np.array(self._Value(context, "objects_positions",
                                                   np.zeros((0, 3)))).reshape(-1, 3),
            robot_positions=np.array(self._Value(context, "tcp_history",
                                                 np.zeros((0, 3)))).reshape(-1, 3),
            gaze=np.array(self._Value(context, "gaze_history", np.zeros((0, 12)))).reshape(-1, 12),
            camera_image=camera_image)
        try:
            target = np.asarray(self.Plan(request), dtype=float)
        finally:
            live_context.clear()
        output.SetFromVector(target if target.shape == (3,) else np.full(3, np.nan))
