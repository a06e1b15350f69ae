"""MMIPN end to end on a tiny dataset: generate, train, evaluate, then grasp with the result.

1. ``GenerateDataset`` runs the task with the simulated operator and stores, at each grasp
   decision, what a grasp planner receives (the operator's view, the last TCP positions and
   gaze frames, the cube positions) and the true target: one sample per decision.
2. ``train`` fits MMIPN (L1 loss, Adam) on most samples, holding some out; ``save_checkpoint``
   writes it.
3. The held-out samples are scored with the package's metrics beside the baselines (vertical
   descent, the cube nearest the gripper, the cube nearest the gaze).
4. ``MmipnGraspPlanner(checkpoint)`` plans the supervised grasp of a simulated operator's next
   decision (``--grasp`` runs that grasp to its end).

A handful of samples teaches the network little (the paper used 3 x 125): this shows the
pipeline, not MMIPN's accuracy. Each sample costs a grasp decision of simulated task (about
10 s of simulation), so the dataset dominates the run time.

    .venv/bin/python examples/mmipn_small.py               # 2 samples, 20 epochs, about 17 s
    .venv/bin/python examples/mmipn_small.py --samples 8   # more data
    .venv/bin/python examples/mmipn_small.py --grasp       # and run the planned grasp
    .venv/bin/python examples/mmipn_small.py --short       # 2 samples, 3 epochs (the test)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from mirage_drake import LoadScenario
from mirage_drake.mmipn.dataset import SubsetArrays, load_dataset
from mirage_drake.mmipn.evaluate import baselines, metrics
from mirage_drake.mmipn.train import predict, save_checkpoint, train
from mirage_drake.operator_model.profile import LoadOperatorProfile, ParticipantProfile
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.mmipn_grasp_planner import MmipnGraspPlanner
from mirage_drake.systems.simulated_operator import SimulatedOperator
from mirage_drake.task.dataset_generation import GenerateDataset


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true",
                        help="draw the final grasp in Meshcat (the dataset runs headless)")
    parser.add_argument("--short", action="store_true", help="2 samples, 3 epochs (CI)")
    parser.add_argument("--out", type=Path, help="output folder (default: a temporary one)")
    parser.add_argument("--samples", type=int, help="samples (grasp decisions), >= 2")
    parser.add_argument("--epochs", type=int, help="training epochs")
    parser.add_argument("--grasp", action="store_true",
                        help="run the planned grasp to its end and say what it lifted")
    return parser.parse_args()


def main() -> int:
    args = ParseArguments()
    samples = args.samples or 2
    epochs = args.epochs or (3 if args.short else 20)
    out = args.out or Path(tempfile.mkdtemp(prefix="mirage_mmipn_small_"))
    out.mkdir(parents=True, exist_ok=True)
    scenario = LoadScenario()

    # 1. The dataset: one simulated subject (the expert profile) doing the task.
    data = GenerateDataset(scenario, out / "dataset", subjects=1, samples_per_subject=samples,
                           seed=0, operator="expert", progress=print)
    arrays = load_dataset(data)
    print(f"dataset {data}: {len(arrays['subject'])} samples, image "
          f"{arrays['image'].shape[1]}x{arrays['image'].shape[2]}, "
          f"{arrays['objects_positions'].shape[1]} cubes each")

    # 2. Training, with a held-out split by sample.
    model, history = train(arrays, epochs=epochs, seed=0, progress=False)
    checkpoint = save_checkpoint(out / "mmipn.pt", model, model.config, history["normalisation"])
    print(f"trained {epochs} epochs in {history['wall_s']:.1f} s on "
          f"{len(history['train_indices'])} samples: training MAE "
          f"{1000 * history['train_loss'][-1]:.1f} mm; checkpoint {checkpoint}")

    # 3. The held-out samples: the model beside the baselines.
    held_out = history["val_indices"]
    test = SubsetArrays(arrays, held_out)
    rows = {"MMIPN": metrics(predict(model, arrays, held_out), test), **baselines(test)}
    print(f"held out ({len(held_out)} sample(s)):  MAE (mm)  nearest the target cube")
    for name, row in rows.items():
        print(f"  {name:16s} {row['mae_mm']:8.1f}  {100 * row['selection_accuracy']:5.0f} %")

    # 4. The checkpoint as the grasp planner of a simulated operator's next grasp decision.
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}")
    scenario.teleop.condition = "mmipn"
    planner = MmipnGraspPlanner(checkpoint, grasp_height=scenario.teleop.grasp.grasp_height,
                                workspace=tuple(scenario.teleop.guard.workspace[:4]))
    operator = SimulatedOperator(
        ParticipantProfile(LoadOperatorProfile("expert"), 1),
        calibration=HeadsetCalibration(scenario), k_m=scenario.teleop.mapping.k_m,
        eye_position_R=np.asarray(scenario.camera.eye_position), seed=1,
        grasp_height=scenario.teleop.grasp.grasp_height,
        headset_rate=scenario.teleop.headset_rate)
    diagram = MakeTeleopDiagram(scenario, meshcat, source=operator, grasp_planner=planner)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    names = [cube.name for cube in scenario.cubes.cubes]
    target = names.index("red")
    diagram.GetInputPort("target_index").FixValue(context, [float(target)])  # The prompt.

    def Supervised() -> bool:
        return diagram.GetOutputPort("supervised").Eval(context)[0] > 0.5

    while not Supervised() and context.get_time() < 30.0:  # Until the operator presses A.
        simulator.AdvanceTo(context.get_time() + 0.1)
    if not planner.estimates:
        print("the operator made no grasp decision within 30 s")
        return 1
    cubes = diagram.GetOutputPort("objects.positions").Eval(context)
    estimate = planner.estimates[0]
    grasp = diagram.GetOutputPort("grasp_target").Eval(context)
    nearest = int(np.argmin(np.linalg.norm(cubes - estimate, axis=1)))
    print(f"at {context.get_time():.1f} s the operator asked to grasp the {names[target]} "
          f"cube; MMIPN's estimate is {1000 * np.linalg.norm(estimate - cubes[target]):.0f} mm "
          f"from it (nearest cube: {names[nearest]}); the grasp goes to "
          f"({grasp[0]:+.3f}, {grasp[1]:+.3f}) m"
          + (" (fallback: straight below the gripper)" if planner.fallbacks else ""))
    if nearest != target:
        print(f"  (a network trained on {len(history['train_indices'])} sample(s) has learnt "
              "little: the scenarios' packaged one, clutter_cues, came from 1500, the paper's "
              "from 375)")
    if args.grasp:
        while Supervised() and context.get_time() < 40.0:
            simulator.AdvanceTo(context.get_time() + 0.1)
        lifted = diagram.GetOutputPort("objects.positions").Eval(context)[:, 2] - cubes[:, 2]
        picked = [names[i] for i in np.flatnonzero(lifted > 0.05)]
        print(f"the grasp ended at {context.get_time():.1f} s: "
              + (f"lifted the {picked[0]} cube" if picked else "no cube lifted"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
