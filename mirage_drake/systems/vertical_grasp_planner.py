"""VerticalGraspPlanner: grasp straight below the gripper (the paper's conditions without
MMIPN)."""

from __future__ import annotations

import numpy as np

from mirage_drake.core.grasp_planning import GraspRequest
from mirage_drake.systems.grasp_planner_system import GraspPlannerSystem


class VerticalGraspPlanner(GraspPlannerSystem):
    """Straight below the measured TCP, at ``grasp_height`` (m) above the table.

    Ports:
        input ``X_RT_measured`` (RigidTransform).
        output ``grasp_target`` (3, m).
    """

    def __init__(self, grasp_height: float, *, inputs: tuple[str, ...] = ("X_RT_measured",)):
        # `inputs`: more for a subclass that records what a planner could use.
        super().__init__(inputs=inputs)
        self._grasp_height = grasp_height

    def Plan(self, request: GraspRequest) -> np.ndarray:
        p = request.X_RT.translation()
        return np.array([p[0], p[1], self._grasp_height])
