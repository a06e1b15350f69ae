"""Where the operator stopped, per attempt outcome: the gripper's horizontal distance from the
target cube at each grasp decision, from a study's recordings.

In ``baseline`` and ``va`` the supervised grasp descends vertically from where the operator
stopped, so this distance says whether a failed attempt was the operator's aim (the pads
overlap a 50 mm cube up to 36 mm off its centre) or the grip (a cube lost from a grasp that was
on it). Reads every ``runs/*_{condition}.mcap`` of a study folder (``mirage study --out``
keeps them until they are deleted).

Run: .venv/bin/python scripts/attempt_offsets.py STUDY_FOLDER [--conditions baseline va]
"""

from __future__ import annotations

import argparse
import bisect
import collections
from pathlib import Path

import numpy as np

from mirage_drake.recording.mcap import read_recording
from mirage_drake.scenario import LoadScenario


def _Offsets(path: Path) -> list[tuple[str, float]]:
    """(outcome, offset in m) for each attempt of one run."""
    recording = read_recording(path)
    events = [event for _, event in recording.messages("/task/events")]
    tcp = [(t, pose["position"]) for t, pose in recording.messages("/robot/tcp_pose")]
    objects = [(t, m["positions"]) for t, m in recording.messages("/objects/positions")]
    scenario = LoadScenario(data=recording.metadata["scenario"])
    names = [cube.name for cube in scenario.cubes.cubes]
    tcp_times, object_times = [t for t, _ in tcp], [t for t, _ in objects]
    offsets = []
    for event in events:
        if "outcome" not in event:
            continue
        t = event["decision_time"]
        p = tcp[min(bisect.bisect_left(tcp_times, t), len(tcp) - 1)][1]
        cubes = objects[min(bisect.bisect_left(object_times, t), len(objects) - 1)][1]
        x, y, _ = cubes[names.index(event["target"])]
        offsets.append((event["outcome"], float(np.hypot(x - p["x"], y - p["y"]))))
    return offsets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", type=Path, help="a study folder with its runs/ recordings")
    parser.add_argument("--conditions", nargs="+", default=["baseline", "va"])
    args = parser.parse_args()
    recordings = sorted(r for c in args.conditions for r in args.study.glob(f"runs/*_{c}.mcap"))
    if not recordings:
        raise SystemExit(f"{args.study}/runs has no recordings of {', '.join(args.conditions)}: "
                         "run the study with `mirage study --out` and keep its runs/ folder.")
    by_outcome = collections.defaultdict(list)
    for recording in recordings:
        for outcome, offset in _Offsets(recording):
            by_outcome[outcome].append(1000 * offset)
    print(f"{len(recordings)} runs ({', '.join(args.conditions)}): the gripper's distance from "
          "the target cube at each grasp decision, mm")
    print(f"{'outcome':12s} {'attempts':>8s} {'median':>7s} {'min':>7s} {'max':>7s} "
          f"{'under 30':>9s}")
    for outcome, values in sorted(by_outcome.items()):
        v = np.asarray(values)
        print(f"{outcome:12s} {len(v):8d} {np.median(v):7.1f} {v.min():7.1f} {v.max():7.1f} "
              f"{int((v < 30).sum()):9d}")


if __name__ == "__main__":
    main()
