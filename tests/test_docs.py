"""The documentation stays true by itself: every Python block of the README and the docs runs
as it stands on the page, the site builds with no broken link or failing API import, and the
facts that can be checked against the code are.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "examples" / "README.md",
         *sorted((ROOT / "docs").glob("*.md"))]
SNIPPET_TIMEOUT_S = 600  # A loaded machine; the snippets simulate a few seconds at most.
# Pages that say what is true now carry no history: no dates, issue numbers, commit hashes or
# "this round". (The pages moved from the old README still keep some; CHANGELOG.md and the
# results' own READMEs hold history by design.)
# Every page but the results (each names the commit that made it) and the changelog.
PAGES_WITHOUT_HISTORY = [ROOT / "README.md", ROOT / "examples" / "README.md",
                         *sorted((ROOT / "docs").glob("*.md"))]
HISTORY = re.compile(r"\b20\d\d-\d\d-\d\d\b|\b[Ii]ssue \d+|\bthis round\b|\b[Tt]his session\b"
                     r"|\bNext:|\b[0-9a-f]{7,40}\b(?<![0-9]{7})")


def _PythonBlocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.DOTALL)


SNIPPETS = [(page, index, block) for page in PAGES
            for index, block in enumerate(_PythonBlocks(page))]


def test_there_are_snippets_to_run():
    assert any(page.name == "README.md" and page.parent == ROOT for page, _, _ in SNIPPETS)


@pytest.mark.parametrize("page, index, block", SNIPPETS,
                         ids=[f"{p.relative_to(ROOT)}:{i}" for p, i, _ in SNIPPETS])
def test_every_python_block_runs_as_pasted(page, index, block):
    """Each block, exactly as on the page, in a fresh interpreter from the repository's root
    (as a user pastes it after set-up): exit 0."""
    done = subprocess.run([sys.executable, "-c", block], cwd=ROOT, capture_output=True,
                          text=True, timeout=SNIPPET_TIMEOUT_S, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, f"{page.name} block {index}:\n{done.stderr[-3000:]}"


def test_the_site_builds_strictly(tmp_path):
    """`mkdocs build --strict`: a broken link, a page missing from the files, or an API
    reference that names something the package does not have fails."""
    pytest.importorskip("mkdocs", reason="needs the dev extras (pip install -e '.[dev]')")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                          timeout=600, env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin",
                                            "HOME": str(tmp_path)})
    assert done.returncode == 0, done.stderr[-4000:]
    assert (tmp_path / "site" / "api" / "index.html").is_file()


@pytest.mark.parametrize("page", PAGES_WITHOUT_HISTORY, ids=lambda p: str(p.relative_to(ROOT)))
def test_pages_say_what_is_true_now(page):
    """No dates, issue numbers, commit hashes, "this round" or "Next:" in the prose of the
    pages that describe the present (code blocks aside)."""
    prose = re.sub(r"```.*?```", "", page.read_text(), flags=re.DOTALL)
    found = [m.group(0) for m in HISTORY.finditer(prose)]
    assert not found, f"{page.name}: {found}"


def test_the_readme_is_a_front_page():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250, len(lines)
    assert lines[0] == "# mirage-drake"
    commands = [line for line in lines[:20] if line.startswith("scripts/setup && ")]
    assert len(commands) == 2  # The main job and the tests, each with the whole set-up.


def _Commands() -> list[str]:
    from mirage_drake.cli.main import build_parser

    subparsers = next(a for a in build_parser()._actions
                      if isinstance(a, argparse._SubParsersAction))
    return list(subparsers.choices)


@pytest.mark.parametrize("page", ["README.md", "docs/commands.md"])
def test_the_command_tables_are_mirage_help(page):
    """The tables of commands name exactly the commands `mirage --help` lists."""
    text = (ROOT / page).read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `mirage ")]
    named = set(re.findall(r"`mirage ([a-z-]+)", "\n".join(rows)))
    assert named == set(_Commands())


def test_the_operator_page_names_every_packaged_population():
    from mirage_drake.operator_model.profile import AvailableOperatorProfiles

    text = (ROOT / "docs" / "operator.md").read_text()
    for name in AvailableOperatorProfiles():
        assert f"`{name}`" in text, name


def test_the_results_index_lists_every_committed_study_and_checkpoint():
    from mirage_drake.mmipn.names import PACKAGED_CHECKPOINTS

    index = (ROOT / "docs" / "results" / "README.md").read_text()
    for folder in sorted((ROOT / "docs" / "results").glob("study_*")):
        assert f"`{folder.name}`" in index, folder.name
    for name in PACKAGED_CHECKPOINTS:
        assert f"`{name}`" in index, name


def test_the_layout_page_is_the_tree():
    """docs/layout.md's tree names every module and folder at the package's top level, and
    every entry it lists (the first word of each line) exists."""
    block = re.search(r"```text\n(mirage_drake/\n.*?)```", (ROOT / "docs" / "layout.md")
                      .read_text(), flags=re.DOTALL).group(1)
    package, rest = block.split("\nexamples/", 1)
    named = set(re.findall(r"\b(\w+\.py|\w+/)", package))
    actual = {p.name + ("/" if p.is_dir() else "") for p in (ROOT / "mirage_drake").iterdir()
              if (p.suffix == ".py" or p.is_dir() and (p / "__init__.py").exists()
                  or p.is_dir() and any(p.glob("*.yaml")))
              and p.name not in ("__init__.py", "__main__.py", "__pycache__")}
    assert not actual - named, f"not in docs/layout.md: {sorted(actual - named)}"
    modules = {p.name for p in (ROOT / "mirage_drake").glob("*/*.py")  # Systems: by class.
               if p.name != "__init__.py" and p.parent.name != "systems"}
    assert not modules - named, f"modules not in docs/layout.md: {sorted(modules - named)}"
    listed = [line.split()[0].rstrip(",") for line in package.splitlines()[1:]
              if re.match(r"  \S", line)]
    missing = [name for name in listed if not (ROOT / "mirage_drake" / name).exists()]
    top = [line.split()[0] for line in ("examples/" + rest).splitlines() if line.strip()]
    missing += [name for name in top if not (ROOT / name).exists()]
    assert not missing, f"docs/layout.md lists what is not there: {missing}"


def test_the_scenario_reference_is_the_code():
    """docs/scenario.md's field reference is what scripts/scenario_reference.py writes from
    mirage_drake/scenario/types.py today: every field, its type, default and documented unit;
    every field of the Drake configs the scenario holds."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("scenario_reference",
                                                  ROOT / "scripts" / "scenario_reference.py")
    reference = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reference)
    page = (ROOT / "docs" / "scenario.md").read_text()
    assert reference.MARK in page
    assert page.split(reference.MARK)[1].strip() == reference.Reference().split(
        reference.MARK)[1].strip(), "run: .venv/bin/python scripts/scenario_reference.py --write"
    rows = re.findall(r"^\| `(\w+)` \|", page, flags=re.M)
    assert len(rows) >= 140 and {"sap_near_rigid_threshold", "target_realtime_rate", "focal",
                                 "publish_contacts", "checkpoint", "robot_ip"} <= set(rows)


# Spelled in two pieces so that this file does not itself refer to the folder.
TEAM_FOLDER = re.compile(r"\.\./" + "sha" + r"red\b")


def test_nothing_refers_to_a_file_outside_the_repository():
    """No tracked text file points at the team's folder beside the checkout (a relative path
    up and into it): what a user needs from it is written into the project's own pages."""
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    found = []
    for name in files:
        path = ROOT / name
        if path.suffix in (".py", ".md", ".yaml", ".yml", ".toml", ".cfg", ".txt", ".sh", "") \
                and path.is_file() and path.stat().st_size < 2_000_000:
            text = path.read_text(errors="replace")
            if re.search(TEAM_FOLDER, text):
                found.append(name)
    assert not found, f"refer to the team's folder outside the repository: {found}"
