"""Timing of the hardware loop against the UR emulator: period jitter and missed 2 ms deadlines.

Loops stream servoJ to ``mirage emulate-ur`` (started here, in a child process) through the
real ur-rtde client, one after the other in one process, each for ``--seconds``:

1. compared: ur-rtde's own loop in plain Python (``initPeriod``/``servoJ``/``waitPeriod``, the
   way its examples stream), holding the pose, ur-rtde in this process;
2. the hardware station alone in Drake's Simulator at real-time rate 1, holding the pose;
3. the whole teleoperation diagram on the hardware station, driven by a scripted hand;
4. the same with Meshcat drawing it and Debian's chromium (headless, software WebGL: it takes
   the CPU a browser takes on a machine without a GPU) on the Meshcat page, the loop at normal
   priority (compared) and at ``teleop.realtime_priority`` (80, the default).

The loops run as ``mirage hardware`` runs them, the thread under SCHED_FIFO at the scenario's
``realtime_priority`` where this user may (``mirage_drake/core/realtime.py``; the first line printed
says whether it may), and ur-rtde's child too; the emulator, the robot's stand-in (a real controller
is a machine of its own), runs at SCHED_FIFO 90 where allowed.

Rows 2 and 3 run side by side with ur-rtde in this process (``hardware.ur5e.rtde_process:
in_process``) and in its child process (``child``, the default), there with servoJ pipelined
(the default: a tick waits on the child once, for ``read_state``; ``servo_j_checked`` answers
with the previous target's reply) and awaited (two round trips a tick). The time of every
servoJ is taken where it leaves this process (a pass-through around the control interface or
its proxy), so the figures are what the controller receives, give or take the pipe (0.1-0.2 ms
here). Jitter is
|period - 2 ms|; a missed deadline is a period over 3 ms (the controller then repeats its last
target for a cycle). The last rows time one tick's reads alone (``read_state``, or the five
ur-rtde calls it batches).

Run: python benchmarks/bench_hardware.py [--seconds 60] [--order child,in_process] [--no-browser]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import time

import numpy as np
from bench_live import BrowserOn, RequestRealtimePriorityLine
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.core.realtime import RealtimePriority
from mirage_drake.hardware.emulator import UrEmulatorProcess
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.hardware import ConnectUr5e, MakeHardwareStation
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

PERIOD = 0.002
LATE = 0.003


class TimedControl:
    """ur-rtde's RTDEControlInterface, passing every call through; stamps each servoJ."""

    def __init__(self, control):
        self._control = control
        self.stamps: list[float] = []

    def servoJ(self, *args):  # noqa: N802 - ur-rtde's name.
        self.stamps.append(time.perf_counter())
        return self._control.servoJ(*args)

    def __getattr__(self, name):
        if name == "servo_j_checked":  # The child process's batched servoJ (rtde_process).
            checked = self._control.servo_j_checked

            def stamped(*args):
                self.stamps.append(time.perf_counter())
                return checked(*args)
            return stamped
        return getattr(self._control, name)


def _figures(name: str, stamps: list[float]) -> str:
    periods = np.diff(np.asarray(stamps))
    if periods.size == 0:
        return f"{name:44s} no servoJ sent"
    jitter = np.abs(periods - PERIOD) * 1e6
    late = int(np.sum(periods > LATE))
    return (f"{name:44s} {periods.size:7d} {np.median(periods) * 1e3:7.3f} "
            f"{np.percentile(jitter, 99):9.0f} {np.max(periods) * 1e3:8.1f} "
            f"{late:6d} ({100 * late / periods.size:.2f} %)")


def _plain_loop(control, seconds: float, q) -> list[float]:
    timed = TimedControl(control)
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        start = control.initPeriod()
        timed.servoJ(list(q), 0.0, 0.0, PERIOD, 0.1, 300.0)
        control.waitPeriod(start)
    return timed.stamps


def _station_loop(scenario, control, receive, seconds: float, teleop: bool,
                  browser: bool = False) -> list[float]:
    if not browser:
        return _run_station(scenario, control, receive, seconds, teleop, None)
    meshcat = Meshcat()
    # The browser first, the watchdog kicked meanwhile: its start takes longer than the
    # watchdog allows between two runs.
    kicker = _WatchdogKicker(control)
    with BrowserOn(meshcat):
        kicker.stop()
        return _run_station(scenario, control, receive, seconds, teleop, meshcat)


class _WatchdogKicker:
    """Kicks the control program's watchdog from a thread until ``stop()``."""

    def __init__(self, control):
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(control,), daemon=True)
        self._thread.start()

    def _run(self, control) -> None:
        while not self._done.wait(0.1):
            control.kickWatchdog()

    def stop(self) -> None:
        self._done.set()
        self._thread.join()


def _run_station(scenario, control, receive, seconds: float, teleop: bool,
                 meshcat) -> list[float]:
    timed = TimedControl(control)
    station = MakeHardwareStation(scenario, meshcat, control=timed, receive=receive)
    if teleop:
        def hand(t):  # Clutch held, the hand circles slowly: the arm keeps moving.
            p = np.array([0.05 * np.sin(0.5 * t), 1.2, 0.3 + 0.05 * np.cos(0.5 * t) - 0.05])
            return OperatorInput(controller_position=p, grip=True)
        system = MakeTeleopDiagram(scenario, meshcat, source=ScriptedOperatorSource(hand),
                                   station=station)
    else:
        system = station
    simulator = Simulator(system)
    simulator.set_target_realtime_rate(1.0)
    context = simulator.get_mutable_context()
    if not teleop:
        q = receive.getActualQ()
        station.GetInputPort("ur5e.position").FixValue(context, q)
        station.GetInputPort("gripper.command").FixValue(context, [0.085])
    with RealtimePriority(scenario.teleop.realtime_priority):
        simulator.Initialize()
        simulator.AdvanceTo(seconds)
    driver = station.GetSubsystemByName("ur5e_driver")
    status = driver.GetStatus(driver.GetMyContextFromRoot(context))
    if status.mode != "streaming":
        print(f"  (ended {status.mode}: {status.message})")
    control.servoStop()
    return timed.stamps


def _round_trips(receive, seconds: float) -> str:
    """Times ``read_state`` (the child's) or the five ur-rtde reads it batches (in process)."""
    times = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        start = time.perf_counter()
        if hasattr(receive, "read_state"):
            receive.read_state()
        else:
            receive.isConnected(), receive.getActualQ(), receive.getActualQd()
            receive.getSafetyStatusBits(), receive.getTimestamp()
        times.append(time.perf_counter() - start)
        time.sleep(0.002)
    t = np.asarray(times) * 1e6
    return f"{len(t):7d} reads: p50 {np.median(t):6.0f} us, p99 {np.percentile(t, 99):6.0f} us"


def _close(control, receive) -> None:
    control.stopScript()
    control.disconnect()
    receive.disconnect()
    if hasattr(control, "process"):  # ur-rtde's child process.
        control.process.Close()


def _Scenario(where: str, realtime_priority: int | None = None):
    """A 1 Hz watchdog and a 2 s stale-state limit: a stall must show in the figures, not end
    the run. ``realtime_priority`` None: the default."""
    priority = ("" if realtime_priority is None
                else f"\nteleop: {{realtime_priority: {realtime_priority}}}")
    return LoadScenario(data="hardware: {gripper: {link: !NoGripper {}}, ur5e: "
                        "{watchdog_min_frequency: 1.0, max_state_age: 2.0, "
                        f"rtde_process: {where}}}}}{priority}")


def _SetChildPriority(control, priority: int) -> None:
    """Every thread of ur-rtde's child process to SCHED_FIFO ``priority`` (0: normal)."""
    pid = control.process.pid
    for tid in map(int, os.listdir(f"/proc/{pid}/task")):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(tid, os.SCHED_FIFO if priority else os.SCHED_OTHER,
                                  os.sched_param(priority))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--order", default="in_process,child",
                        help="which ur-rtde runs first (the machine's load drifts)")
    parser.add_argument("--no-browser", action="store_true",
                        help="leave out the rows with chromium on the Meshcat page")
    args = parser.parse_args()
    print(RequestRealtimePriorityLine(80))
    order = args.order.split(",")
    assert sorted(order) == ["child", "in_process"], args.order
    # A 1 Hz watchdog and a 2 s stale-state limit: a stall must show in the figures, not end
    # the run.
    scenarios = {where: _Scenario(where) for where in ("in_process", "child")}
    q0 = scenarios["child"].arm.initial_positions
    emulator = UrEmulatorProcess(initial_q=q0, gripper_port=None, realtime_priority=90).start()
    rows, reads = [], {}

    def done(name, stamps):
        rows.append((name, stamps))
        print(f"  ({time.strftime('%H:%M:%S')}) {name}: done", file=sys.stderr, flush=True)
    try:
        control = receive = None
        # One session at a time (the controller takes one RTDE control client).
        for where in order:
            if control is not None:
                _close(control, receive)
            control, receive = ConnectUr5e(scenarios[where])
            if where == "in_process":  # ur-rtde's own loop, on its own interfaces.
                done("compared: ur-rtde initPeriod/waitPeriod loop",
                     _plain_loop(control, args.seconds, q0))
            reads[where] = _round_trips(receive, min(args.seconds, 5.0))
            # The child: servoJ pipelined (the default), then awaited (one more round trip).
            for pipelined in ((True, False) if where == "child" else (None,)):
                label = where
                if pipelined is not None:
                    control.pipelined = pipelined
                    label += ", servoJ " + ("pipelined" if pipelined else "awaited")
                done(f"station alone, {label}", _station_loop(
                    scenarios[where], control, receive, args.seconds, teleop=False))
                done(f"teleop diagram, {label}", _station_loop(
                    scenarios[where], control, receive, args.seconds, teleop=True))
            if where == "child" and not args.no_browser:
                control.pipelined = True
                for priority in (0, scenarios[where].teleop.realtime_priority):
                    _SetChildPriority(control, priority)  # The child as the loop.
                    done("teleop+Meshcat+chromium, " + (f"SCHED_FIFO {priority}" if priority
                                                        else "normal priority"),
                         _station_loop(_Scenario(where, priority), control, receive,
                                       args.seconds, teleop=True, browser=True))
        _close(control, receive)
    finally:
        emulator.stop()
    print(f"hardware loop against the UR emulator, {args.seconds:g} s each, servoJ at 500 Hz")
    print(f"{'loop':44s} {'periods':>7s} {'p50 ms':>7s} {'jit99 us':>9s} {'max ms':>8s} "
          f"{'missed (> 3 ms)':>15s}")
    for name, stamps in rows:
        print(_figures(name, stamps))
    for where, line in reads.items():
        name = f"one tick's reads, {where}"
        print(f"{name:44s} {line}")


if __name__ == "__main__":
    main()
