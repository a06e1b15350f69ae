"""``mirage hardware``: the teleoperation diagram on the real station, in real time.

Each connection step ends within ``hardware.ur5e.connect_timeout`` (``ur_connection``);
Ctrl-C while connecting exits at once. The session prints every change of the arm's status;
after a fault (protective or emergency stop, a lost link, a stopped program) the arm stays
stopped until the operator clears the cause and types ``r`` + Enter to re-arm. Ctrl-C (or
``--duration``) stops the arm and the control program before exiting.
"""

from __future__ import annotations

import select
import sys
from collections.abc import Callable

from pydrake.geometry import Meshcat

from mirage_drake.core.errors import HardwareError
from mirage_drake.core.interrupts import OnImmediateExit
from mirage_drake.core.simulation import MakeSimulator
from mirage_drake.display.meshcat_status import MakeOperatorStatus
from mirage_drake.hardware.ur_connection import DashboardStop
from mirage_drake.scenario import Scenario
from mirage_drake.session.live_loop import RunLive
from mirage_drake.station.hardware import MakeHardwareStation
from mirage_drake.station.teleop import MakeTeleopDiagram

__all__ = ["RunHardwareSession"]

STOPPING = "\nstopping (Ctrl-C; again: stop the program and exit at once)"


def _RearmRequested() -> bool:
    """True when a line starting with ``r`` is waiting on stdin (never blocks)."""
    if sys.stdin is None or sys.stdin.closed or not sys.stdin.isatty():
        return False
    try:
        ready, _, _ = select.select([sys.stdin], [], [], 0)
    except (OSError, ValueError):
        return False
    return bool(ready) and sys.stdin.readline().strip().lower().startswith("r")


def RunHardwareSession(scenario: Scenario, meshcat: Meshcat | None,
                       make_source: Callable[[], object], *, duration: float | None = None,
                       say: Callable[[str], None] | None = None) -> int:
    """Connects, runs until ``duration`` seconds or Ctrl-C, stops the arm; returns 0, 1 when
    the session ended in a fault, 130 when Ctrl-C came while connecting.

    Raises:
        HardwareError: a connection step failed (its message names the step and what to check).
    """
    say = say or (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        station = MakeHardwareStation(scenario, meshcat)
    except KeyboardInterrupt:  # Whatever was connected has been closed.
        say(f"stopped (Ctrl-C) while connecting to the UR5e at {scenario.hardware.ur5e.robot_ip}:"
            " nothing was commanded")
        return 130
    driver = station.GetSubsystemByName("ur5e_driver")
    driver_context = None
    robot_ip = scenario.hardware.ur5e.robot_ip

    def stop_now() -> str:
        # A second Ctrl-C: the main thread may be inside an RTDE call, so the stop goes over a
        # dashboard connection of its own; ur-rtde's child process ends with this one.
        return f"the arm's program stopped (dashboard at {robot_ip}: {DashboardStop(robot_ip)})"

    # From the first command the arm may get until it is stopped.
    with OnImmediateExit(stop_now):
        try:
            source = make_source()
            diagram = MakeTeleopDiagram(scenario, meshcat, source, station=station)
            simulator = MakeSimulator(diagram, scenario.simulator)
            root = simulator.get_mutable_context()
            driver_context = driver.GetMyMutableContextFromRoot(root)
            simulator.Initialize()
            if meshcat is not None:
                say(f"Meshcat: {meshcat.web_url()}")
            last = None
            line = MakeOperatorStatus(diagram, meshcat, scenario, source,
                                      extra=lambda context: "arm " + driver.GetStatus(
                                          driver.GetMyContextFromRoot(context)).mode)

            def on_step(root) -> None:
                nonlocal last
                status = driver.GetStatus(driver_context)
                if (status.mode, status.message) != last:
                    last = (status.mode, status.message)
                    line.Finish()
                    say(f"[{root.get_time():8.2f} s] arm {status.mode}: {status.message}")
                    if status.mode == "fault":
                        say("clear the cause (pendant), then type r + Enter to re-arm")
                if status.mode == "fault" and _RearmRequested():
                    try:
                        driver.Rearm(driver_context)
                    except HardwareError as e:
                        say(f"re-arm refused: {e}")
                line.Update(root)

            # The loop's thread real-time while it streams (restored after: the caller may be a
            # longer-lived process); Meshcat's and the other threads were started at normal
            # priority before, so drawing cannot delay a tick.
            interrupted = RunLive(simulator, duration, on_step=on_step, say=say,
                                  realtime_priority=scenario.teleop.realtime_priority,
                                  who="the 500 Hz loop")
            line.Finish()
            if interrupted:
                say(STOPPING)
        except KeyboardInterrupt:  # While the source or the diagram was being made.
            say(STOPPING)
        finally:
            driver.Stop()
            if station.HasSubsystemNamed("gripper_driver"):
                station.GetSubsystemByName("gripper_driver").Close()
    if driver_context is None:
        return 1
    return 1 if driver.GetStatus(driver_context).mode == "fault" else 0
