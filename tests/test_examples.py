"""Every script in examples/ runs (its ``--short`` run) and says what it did, so none of them
rots (``tests/test_docs.py`` runs the README's and the docs' Python blocks as they stand).

Each example runs in a subprocess with this interpreter (the venv's), as a user would run it;
the checks are on its exit status, its output files and a line of what it printed. No timing
is asserted: the timeouts only stop a hung run on a loaded machine.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES_DIR = ROOT / "examples"
EXAMPLES = sorted(path.stem for path in EXAMPLES_DIR.glob("*.py") if not path.name.startswith("_"))
DOCUMENTED = {"station", "scripted_teleop", "keyboard_teleop", "task_block",
              "custom_grasp_planner", "mmipn_small", "replay", "hardware_dry_run",
              "small_study", "own_diagram"}
# What each example's output must show (a regular expression, searched in stdout); an example
# without an entry must at least print something.
KEY_LINES = {
    "station": r"turned the shoulder 0\.3 rad: TCP moved \d+\.\d cm",
    "scripted_teleop": r"the TCP moved \d+\.\d cm",
    "keyboard_teleop": r"the TCP moved 0\.00 mm \(no key pressed\)",
    "task_block": r"grasps\s+\d+ of \d+ attempts",
    "custom_grasp_planner": r"the \w+ cube was lifted \d+\.\d cm \(grasp success\)",
    "mmipn_small": r"MMIPN's estimate is \d+ mm from it",
    "replay": r"/robot/joint_positions: .* max joint difference",
    "hardware_dry_run": r"the emulated arm's flange moved",
    "small_study": r"means per condition",
    "own_diagram": r"clearance above the nearest cube went from \d+\.\d cm to \d+\.\d cm",
}
OUTPUT_FILES = {
    "station": ["operator_view.png"],
    "scripted_teleop": ["tcp_path_and_force.png"],
    "task_block": ["events.json", "summary.json"],
    "mmipn_small": ["mmipn.pt", "dataset/samples.npz"],
    "replay": ["original.mcap", "replay.mcap"],
    "small_study": ["study.csv"],
    "own_diagram": ["clearance.json"],
}
TIMEOUT_S = {"small_study": 1800, "mmipn_small": 900}  # Others: DEFAULT_TIMEOUT_S.
DEFAULT_TIMEOUT_S = 600
HARDWARE_PORTS_BUSY = 3  # hardware_dry_run's exit status when the UR ports are taken.


def RunExample(name: str, *arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLES_DIR / f"{name}.py"), *arguments],
                          cwd=ROOT, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          timeout=TIMEOUT_S.get(name, DEFAULT_TIMEOUT_S))


def test_the_examples_are_the_documented_ones():
    """examples/ holds exactly the documented examples (a new one: add it here and in the
    README's Examples section)."""
    assert set(EXAMPLES) == DOCUMENTED


def test_the_readme_and_examples_readme_list_every_example_with_its_docstring_time():
    """The README's Examples table and examples/README.md name each script, with the same
    wall time as the script's own docstring (its first "about N s")."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Examples", 1)[1].split("\n## ", 1)[0]
    listing = (EXAMPLES_DIR / "README.md").read_text()
    for name in EXAMPLES:
        docstring = (EXAMPLES_DIR / f"{name}.py").read_text().split('"""')[1]
        time = re.search(r"about (\d+ (?:s|min))", docstring)
        for text in (section, listing):
            row = next((line for line in text.splitlines() if f"{name}.py" in line), None)
            assert row is not None, name
            if time:
                assert time.group(1) in row, (name, time.group(1), row)


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_runs(name, tmp_path):
    """``examples/NAME.py --short --out DIR`` exits 0, writes its files and prints its result."""
    if name == "hardware_dry_run":
        pytest.importorskip("rtde_control", reason="needs ur-rtde (pip install ur-rtde==1.6.5)")
    result = RunExample(name, "--short", "--out", str(tmp_path))
    output = f"stdout:\n{result.stdout}\nstderr:\n{result.stderr}"
    if name == "hardware_dry_run" and result.returncode == HARDWARE_PORTS_BUSY:
        pytest.skip(f"the standard UR ports are taken: {result.stdout.strip()}")
    assert result.returncode == 0, output
    assert result.stdout.strip(), output
    if name in KEY_LINES:
        assert re.search(KEY_LINES[name], result.stdout), output
    for file in OUTPUT_FILES.get(name, []):
        assert (tmp_path / file).is_file(), f"{file} missing; {output}"
    if name == "custom_grasp_planner":  # The grasp went to the cube the operator looked at.
        looked = re.search(r"looks at the (\w+) cube", result.stdout).group(1)
        chosen = re.search(r"the planner chose the (\w+) cube", result.stdout).group(1)
        assert looked == chosen, output
    if name == "replay":  # The replay reproduces the joints.
        differences = re.findall(r"max joint difference (\S+) rad", result.stdout)
        assert len(differences) == 2 and max(map(float, differences)) <= 1e-9, output


def test_station_example_draws_in_meshcat(tmp_path):
    """``--meshcat`` starts a Meshcat server and prints its URL (without a terminal the script
    does not wait for Enter)."""
    result = RunExample("station", "--short", "--meshcat", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert re.search(r"Meshcat: http://\S+:\d+", result.stdout), result.stdout
