"""MMIPN on the CPU: inference after warm-up (p50, p99), the cold start apart, and training.

Prints beside the paper's figure (249.3 +- 7.1 ms per inference on an RTX 4060 laptop):
  - cold start: loading a packaged checkpoint and the first estimate;
  - warm inference: 200 estimates on the inputs of real grasp requests' shape (160x160 image,
    T = 3, 4 objects), for the scenarios' checkpoint (`clutter_cues`, MMIPN-select with object
    cues) and the paper's regression MMIPN (`clutter_mmipn`), taking turns;
  - the wall time of a 100-epoch training on 375 samples (the paper's dataset size; synthetic
    samples here, so only the time means anything).

Run: python benchmarks/bench_mmipn.py [--skip-training]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mirage_drake.mmipn.dataset import MakeSyntheticDataset
from mirage_drake.mmipn.estimator import MmipnEstimator
from mirage_drake.mmipn.names import ResolveCheckpoint
from mirage_drake.mmipn.train import train
from mirage_drake.scenario import MmipnConfig

CHECKPOINTS = (MmipnConfig().checkpoint, "clutter_mmipn")  # ours, the paper's regression


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-training", action="store_true")
    args = parser.parse_args()
    data = MakeSyntheticDataset(200, seed=0)

    def inputs(i):
        return (data["image"][i], data["robot_positions"][i], data["objects_positions"][i],
                data["gaze"][i])

    estimators, cold = {}, {}
    for name in CHECKPOINTS:
        start = time.perf_counter()
        estimators[name] = MmipnEstimator(ResolveCheckpoint(name))
        estimators[name].estimate(*inputs(0))
        cold[name] = time.perf_counter() - start
    times = {name: [] for name in CHECKPOINTS}
    for i in range(len(data["image"])):
        for name, estimator in estimators.items():  # In turns: a drifting machine slows both.
            start = time.perf_counter()
            estimator.estimate(*inputs(i))
            times[name].append(time.perf_counter() - start)
    print("MMIPN benchmark (CPU)")
    for name in CHECKPOINTS:
        p50, p99 = np.percentile(1e3 * np.array(times[name]), [50, 99])
        print(f"  {name}: cold start (load checkpoint + first estimate) {1e3 * cold[name]:.1f} "
              f"ms; warm inference, {len(times[name])} estimates: p50 {p50:.2f} ms, "
              f"p99 {p99:.2f} ms")
    print("  compared: the paper, RTX 4060 laptop: 249.3 +- 7.1 ms per inference")
    if not args.skip_training:
        data = MakeSyntheticDataset(375, seed=0)
        start = time.perf_counter()
        train(data, epochs=100, seed=0, progress=False)
        print(f"  training, 100 epochs on 375 samples (batch 8): "
              f"{time.perf_counter() - start:.1f} s wall")


if __name__ == "__main__":
    main()
