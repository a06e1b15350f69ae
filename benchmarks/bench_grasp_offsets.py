"""Grasp success against how far off the cube's centre the gripper closes, per physics.

The task's operators rarely stop over a cube's centre (the simulated novices' decisions in a
study are often 2-4 cm off), so a physics configuration must hold off-centre grasps the way
the real 2F-85 would: while the pads overlap the cube's faces. For each offset across the
pads (the pad's width direction; along the closing axis the closing fingers centre the cube
anyway) and each configuration, the same seeded vertical grasps (``bench_station``'s: the
cube, its placement and yaw from the seed, the gripper's yaw fixed) are run, and the lifts
that held are counted.

Run: python benchmarks/bench_grasp_offsets.py [--seeds 8] [--offsets 0 10 20 25 30 34]
                                             [--only old new new_2ms ...]
"""

from __future__ import annotations

import argparse

from bench_station import NEW, NEW_2MS, OLD, new_with, seeded_grasp

# key: (label, scenario text)
CONFIGURATIONS = {
    "old": ("old: every part hydroelastic, box pads", OLD),
    "new": ("new (default): hydroelastic pads and cubes", NEW),
    "new_2ms": ("  new, plant step 2 ms, threshold 1.0", NEW_2MS),
    "point_spheres": ("  new, point contact, sphere pads",
                      new_with(plant={"contact_model": "point"},
                               physics={"pad_geometry": "spheres"})),
    "point_box": ("  new, point contact, box pads", new_with(plant={"contact_model": "point"})),
    "point_grid": ("  new, point contact, full-face sphere grid",
                   new_with(plant={"contact_model": "point"},
                            physics={"pad_geometry": "sphere_grid"})),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8, help="grasps per offset and configuration")
    parser.add_argument("--offsets", type=float, nargs="+", default=[0, 10, 20, 25, 30, 34],
                        help="offsets across the pads, mm (the pad is 22 mm wide, the cube 50)")
    parser.add_argument("--only", nargs="+", choices=list(CONFIGURATIONS),
                        default=list(CONFIGURATIONS), help="which configurations (default: all)")
    args = parser.parse_args()
    print(f"grasp success over {args.seeds} seeded vertical grasps per cell, offset across the "
          "pads (mm); the pads overlap a 50 mm cube while the offset < 25 + 11 = 36 mm")
    print(f"{'configuration':44s}" + "".join(f"{o:>7.0f}" for o in args.offsets))
    for label, text in (CONFIGURATIONS[key] for key in args.only):
        cells = []
        for offset in args.offsets:
            held = sum(seeded_grasp(text, seed, offset=(offset / 1000, 0.0)).success
                       for seed in range(args.seeds))
            cells.append(f"{held:>4d}/{args.seeds:<2d}")
        print(f"{label:44s}" + "".join(cells), flush=True)


if __name__ == "__main__":
    main()
