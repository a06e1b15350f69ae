"""The grasp planners as Systems in the teleop diagram: wired by name, read once per grasp
request, and the operator's view rendered only then."""

import numpy as np
import pytest
from pydrake.systems.framework import LeafSystem
from test_teleop_diagram import HAND_START, Rig

from mirage_drake.core.errors import MirageError
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.grasp_planner_system import GraspPlannerSystem
from mirage_drake.systems.rgba_to_rgb import RgbaToRgb
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource


def _press_a_at(*times):
    """A still hand that presses A for 50 ms at each of ``times``."""
    def script(t):
        return OperatorInput(controller_position=HAND_START,
                             button_a=any(t0 <= t < t0 + 0.05 for t0 in times))
    return script


@pytest.fixture
def renders(monkeypatch):
    """Counts the operator-view renders (every rendered image passes RgbaToRgb)."""
    count = {"n": 0}
    calc = RgbaToRgb._Calc

    def counting(self, context, output):
        count["n"] += 1
        calc(self, context, output)
    monkeypatch.setattr(RgbaToRgb, "_Calc", counting)
    return count


class _FixedTarget(GraspPlannerSystem):
    """Grasps at ``target``; looks at the operator's view at every request."""

    def __init__(self, target):
        super().__init__(inputs=("camera_image",))
        self.target, self.images = np.asarray(target, dtype=float), []

    def Plan(self, request):
        self.images.append(request.camera_image())
        return self.target


def test_the_camera_renders_only_at_grasp_requests(renders):
    """One A press in 9 s of teleop at 500 Hz: the planner runs once, the view is rendered
    once, and the grasp goes to the planner's output."""
    rig = Rig(_press_a_at(0.5), grasp_planner=_FixedTarget([0.05, 0.5, 0.013]))
    planner = rig.teleop.GetSubsystemByName("grasp_planner")
    assert renders["n"] == 0
    rig.advance(1.0)
    assert renders["n"] == 1 and len(planner.images) == 1
    sensor = rig.scenario.camera.sensor
    assert planner.images[0].shape == (sensor.height, sensor.width, 3)
    target = rig.teleop.GetOutputPort("grasp_target").Eval(
        rig.teleop.GetMyContextFromRoot(rig.context))
    np.testing.assert_allclose(target, [0.05, 0.5, 0.013])
    lowest = np.inf
    while rig.context.get_time() < 9.0:
        rig.advance(rig.context.get_time() + 0.05)
        lowest = min(lowest, rig.tcp()[2])
    assert lowest == pytest.approx(0.013, abs=3e-3)  # It went down to the planned height.
    assert renders["n"] == 1  # Nothing else in the diagram rendered.


def test_the_baseline_planner_never_renders(renders):
    """Vertical descent uses the measured TCP only: a grasp request renders nothing, and the
    grasp target is straight below the gripper."""
    rig = Rig(_press_a_at(0.3))
    tcp = rig.tcp()
    rig.advance(0.6)
    target = rig.teleop.GetOutputPort("grasp_target").Eval(
        rig.teleop.GetMyContextFromRoot(rig.context))
    np.testing.assert_allclose(target[:2], tcp[:2], atol=1e-3)
    assert target[2] == rig.scenario.teleop.grasp.grasp_height
    assert renders["n"] == 0


def test_the_planner_is_a_named_system_of_the_diagram():
    scenario = LoadScenario()
    diagram = MakeTeleopDiagram(scenario, source=ScriptedOperatorSource(_press_a_at()))
    planner = diagram.GetSubsystemByName("grasp_planner")
    assert type(planner).__name__ == "VerticalGraspPlanner"
    assert planner.HasOutputPort("grasp_target")


class _HintedPlanner(LeafSystem):
    """A planner not derived from GraspPlannerSystem, with an input of its own."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("user_hint", 3)
        self.DeclareVectorOutputPort("grasp_target", 3, lambda c, o: o.SetFromVector(
            self.get_input_port(0).Eval(c)))


def test_any_system_with_a_grasp_target_output_is_a_planner():
    """Its own inputs become inputs of the diagram, for the user to feed."""
    diagram = MakeTeleopDiagram(LoadScenario(), source=ScriptedOperatorSource(_press_a_at()),
                                grasp_planner=_HintedPlanner())
    assert diagram.HasInputPort("user_hint")


def test_a_system_without_grasp_target_is_refused_with_what_a_planner_is():
    class NotAPlanner(LeafSystem):
        pass

    with pytest.raises(MirageError, match="no grasp_target output"):
        MakeTeleopDiagram(LoadScenario(), source=ScriptedOperatorSource(_press_a_at()),
                          grasp_planner=NotAPlanner())
