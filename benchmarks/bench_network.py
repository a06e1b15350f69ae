"""Loopback latency from a headset packet leaving the client to the joint command changing.

A client in a separate process streams frames at 90 Hz to a NetworkOperatorSource inside the
baseline teleop diagram, which the Simulator runs in real time. Every 0.4 s the client steps
the hand 1 cm (clutch held) and notes the monotonic time the first frame of the step left.
The simulation notes the monotonic time of the first simulator step at which
``ur5e.position_commanded`` (what the station receives, after the IK and the joint limiter)
moves after having been still. Both clocks are CLOCK_MONOTONIC on the same machine.

The figure includes the wait for the source's next sample (at the 2 ms control period: mean
~1 ms; before, at 90 Hz: ~5.6 ms), one control tick for the joint limiter to take the new
target (the mapping, guard and IK feed through), and the step quantization of the detection.
A simulation that falls behind real time (a loaded machine) adds its lag to the tail.

Run: python benchmarks/bench_network.py [--steps 40]
"""

from __future__ import annotations

import argparse
import multiprocessing
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.network_operator_source import NetworkOperatorSource

PAPER_LOOP_MS = (56.0, 3.8)  # The paper's end-to-end loop latency, mean +- sd.
TOKEN = "bench"
HAND = np.array([0.0, 1.2, 0.3])
STEP_PERIOD_S = 0.4
STILL = 1e-9  # rad: a command that moved less than this is still.


def client_process(url: str, steps: int, out) -> None:
    from mirage_drake.network.client import HeadsetClient

    sent_at = []
    with HeadsetClient(url, TOKEN) as client:
        start = time.monotonic()
        offset, step = 0.0, 0
        next_step = start + 1.0  # Settle first.
        while step < steps:
            now = time.monotonic()
            first_of_step = False
            if now >= next_step:
                offset = 0.01 if offset == 0.0 else 0.0
                step += 1
                next_step += STEP_PERIOD_S
                first_of_step = True
            t_send = time.monotonic()
            client.send(OperatorInput(controller_position=HAND + [offset, 0, 0], grip=True))
            if first_of_step:
                sent_at.append(t_send)
            time.sleep(max(0.0, 1 / 90 - (time.monotonic() - now)))
        time.sleep(STEP_PERIOD_S)
    out.put(sent_at)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40)
    args = parser.parse_args()
    scenario = LoadScenario(data="teleop: {condition: baseline}")
    source = NetworkOperatorSource(token=TOKEN)
    teleop = MakeTeleopDiagram(scenario, source=source)
    simulator = Simulator(teleop)
    context = simulator.get_mutable_context()
    command = teleop.GetOutputPort("ur5e.position_commanded")
    onsets = []
    previous = {"q": None, "still": True}

    def monitor(root_context):
        q = command.Eval(root_context).copy()
        if previous["q"] is not None:
            moved = np.max(np.abs(q - previous["q"])) > STILL
            if moved and previous["still"]:
                onsets.append(time.monotonic())
            previous["still"] = not moved
        previous["q"] = q
        from pydrake.systems.framework import EventStatus

        return EventStatus.Succeeded()

    out = multiprocessing.get_context("spawn").Queue()
    client = multiprocessing.get_context("spawn").Process(
        target=client_process, args=(source.url, args.steps, out), daemon=True)
    client.start()
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    simulator.set_monitor(monitor)
    duration = 1.5 + STEP_PERIOD_S * (args.steps + 2) + 3.0  # + process start-up.
    while client.is_alive() and context.get_time() < duration + 10:
        simulator.AdvanceTo(context.get_time() + 0.1)
    sent_at = out.get(timeout=10)
    client.join(timeout=5)
    source.Close()

    latencies = []
    for t_send in sent_at:
        after = [t for t in onsets if t >= t_send]
        if after and after[0] - t_send < STEP_PERIOD_S:
            latencies.append(after[0] - t_send)
    ms = 1e3 * np.array(latencies)
    print(f"time step {scenario.time_step * 1e3:g} ms, source period {1e3 * source.period:.1f} ms, "
          f"realtime rate {simulator.get_actual_realtime_rate():.2f}")
    print(f"steps sent {len(sent_at)}, matched {len(ms)}")
    if len(ms):
        print(f"packet -> ur5e.position_commanded (loopback): p50 {np.percentile(ms, 50):.1f} ms, "
              f"p99 {np.percentile(ms, 99):.1f} ms, mean {ms.mean():.1f} +- {ms.std():.1f} ms")
    print(f"paper's loop latency (headset -> robot): {PAPER_LOOP_MS[0]} +- {PAPER_LOOP_MS[1]} ms")


if __name__ == "__main__":
    main()
