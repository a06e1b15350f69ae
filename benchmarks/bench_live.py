"""Live teleoperation in real time: headless, with Meshcat, and with a real browser on the page.

`mirage teleop` advances the teleop diagram at a target real-time rate of 1 in steps of 50 ms
(`session.live_loop.RunLive`), with the status line and, when Meshcat is on, the board in the
scene, its thread under SCHED_FIFO at ``teleop.realtime_priority`` (80) where this user may
(``mirage_drake/core/realtime.py``; the first line printed says whether it may). This benchmark runs
that same loop with a scripted hand (clutch held, circling, so the arm moves and every Meshcat
publish has new poses) in four configurations, one after the other in one process:
  - headless (no Meshcat),
  - Meshcat with no browser connected,
  - Meshcat with Debian's chromium (headless, software WebGL, via Playwright) showing the page,
    the loop at normal priority (compared: before the loop ran real-time) and at SCHED_FIFO 80,
and prints for each: the real-time factor over the run (simulated / wall seconds; the loop
cannot run ahead of real time, so 1.00 means it kept up), how far it fell behind real time at
worst, the share of 50 ms steps that finished late, and the free-running factor (no real-time
cap: the headroom). The browser's own CPU use counts: it shares this machine's cores, as a
browser on the operator's machine does.

Run: python benchmarks/bench_live.py [--seconds 60] [--free-seconds 15]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import threading
import time

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.geometry import Meshcat

from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.core.realtime import RequestRealtimePriority
from mirage_drake.core.simulation import MakeSimulator
from mirage_drake.display.meshcat_status import MakeOperatorStatus
from mirage_drake.scenario import LoadScenario
from mirage_drake.session.live_loop import STEP as STEP_S
from mirage_drake.session.live_loop import RunLive
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

_NULL = open(os.devnull, "w")  # noqa: SIM115 - the status lines' sink for the whole run.


def CirclingHand(t: float) -> OperatorInput:
    """The clutch held, the hand circling 5 cm in the horizontal plane every 4 s (the headset
    frame: y up), so the arm keeps moving."""
    angle = 2 * np.pi * t / 4.0
    return OperatorInput(time=t, controller_position=[0.05 * np.cos(angle), 1.2,
                                                      0.3 + 0.05 * np.sin(angle)], grip=True)


def _Build(scenario, meshcat):
    source = ScriptedOperatorSource(CirclingHand, rate=90.0)
    diagram = MakeTeleopDiagram(scenario, meshcat, source)
    simulator = MakeSimulator(diagram, scenario.simulator)
    simulator.Initialize()
    # The line goes to the null device: drawing the board counts, the terminal does not.
    with contextlib.redirect_stderr(_NULL):
        status = MakeOperatorStatus(diagram, meshcat, scenario, source)
    return simulator, status


def MeasureLive(scenario, meshcat, seconds: float, realtime_priority: int = 0) -> dict:
    """The `mirage teleop` loop itself (``RunLive``, the scenario's simulator at real-time rate
    1) for ``seconds`` of simulated time, its thread under SCHED_FIFO ``realtime_priority``
    where allowed (0: normal), measuring how far behind real time it falls."""
    live = LoadScenario(data=yaml_dump_typed(scenario), overrides={
        "simulator": {"target_realtime_rate": 1.0}})
    simulator, status = _Build(live, meshcat)
    context = simulator.get_context()
    t0, wall0 = context.get_time(), time.monotonic()
    behind, late, steps = 0.0, 0, 0

    def on_step(context) -> None:
        nonlocal behind, late, steps
        status.Update(context)
        lag = (time.monotonic() - wall0) - (context.get_time() - t0)
        behind = max(behind, lag)
        late += lag > STEP_S
        steps += 1

    RunLive(simulator, t0 + seconds, on_step=on_step, realtime_priority=realtime_priority,
            say=lambda line: None)
    wall = time.monotonic() - wall0
    return {"rtf": (context.get_time() - t0) / wall, "behind_s": behind,
            "late": late / steps}


def RunFree(scenario, meshcat, seconds: float) -> float:
    """The same loop with no real-time cap: the real-time factor it could reach."""
    simulator, status = _Build(scenario, meshcat)
    context = simulator.get_context()
    wall0 = time.monotonic()
    while context.get_time() < seconds:
        simulator.AdvanceTo(context.get_time() + STEP_S)
        status.Update(context)
    return context.get_time() / (time.monotonic() - wall0)


@contextlib.contextmanager
def BrowserOn(meshcat: Meshcat):
    """Debian's chromium showing the Meshcat page until the block ends."""
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("needs Debian's chromium (apt-get install chromium; scripts/setup "
                         "installs it)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=[
            "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader", "--disable-background-networking"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(meshcat.web_url())
            deadline = time.monotonic() + 120
            while meshcat.GetNumActiveConnections() < 1 and time.monotonic() < deadline:
                time.sleep(0.1)
            if meshcat.GetNumActiveConnections() < 1:
                raise SystemExit("chromium did not connect to Meshcat within 120 s")
            yield
        finally:
            browser.close()


def RequestRealtimePriorityLine(priority: int) -> str:
    """Whether this user may run the loop real-time (tried in a throwaway thread)."""
    line = []
    thread = threading.Thread(target=lambda: line.append(RequestRealtimePriority(
        priority, who="real-time scheduling for the loop")[1].split(";")[0]))
    thread.start()
    thread.join()
    return line[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0,
                        help="simulated seconds of each real-time run (default: 60)")
    parser.add_argument("--free-seconds", type=float, default=15.0,
                        help="simulated seconds of each free-running run (default: 15)")
    args = parser.parse_args()
    scenario = LoadScenario()
    priority = scenario.teleop.realtime_priority
    print(RequestRealtimePriorityLine(priority))
    meshcat = Meshcat()
    rows = []
    for name, drawn, browser, live_priority in (
            ("headless (no Meshcat)", None, False, priority),
            ("Meshcat, no browser", meshcat, False, priority),
            ("chromium on the page, normal priority", meshcat, True, 0),
            (f"chromium on the page, SCHED_FIFO {priority}", meshcat, True, priority)):
        with BrowserOn(meshcat) if browser else contextlib.nullcontext():
            live = MeasureLive(scenario, drawn, args.seconds, live_priority)
            free = RunFree(scenario, drawn, args.free_seconds)
        rows.append((name, live, free))
        if drawn is not None:
            meshcat.Delete()
    print(f"live teleop loop (`mirage teleop`: 50 ms steps at real-time rate 1), scripted hand, "
          f"{args.seconds:g} s each; free-running: {args.free_seconds:g} s")
    print(f"{'configuration':40s} {'RTF':>6s} {'behind':>9s} {'late steps':>11s} "
          f"{'free RTF':>9s}")
    for name, live, free in rows:
        print(f"{name:40s} {live['rtf']:6.2f} {1000 * live['behind_s']:7.0f} ms "
              f"{100 * live['late']:10.1f}% {free:9.2f}")
    print("compared: real time 1.00 (the loop cannot run ahead of it)")


if __name__ == "__main__":
    main()
