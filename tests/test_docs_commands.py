"""Every shell command the README and the docs show either runs here as pasted or is marked.

A ```bash block holds what a user types. Each of its lines runs here, from the repository's
root, in the block's order, unless it ends with a marker that says what it needs and a test
machine does not have or should not spend: ``# needs: hardware``, ``# needs: a headset``,
``# needs: the network``, ``# needs: minutes`` (a benchmark) or ``# needs: hours`` (remaking a
checkpoint, a dataset or a whole study). A marked ``mirage`` line is still read by `mirage`'s
own parser (its command and flags exist and take what is given); a marked ``python SCRIPT``
line names a script that exists and whose ``--help`` lists each flag given. The set-up lines
(``scripts/setup ...``) and the test command are what ``.ci/run`` runs. The commands of
``docs/results/`` remake committed results in place (``scripts/check_results`` reruns their
studies in part): they are read as marked lines are, never run here. Output and synopses
(``[options]``, PLACEHOLDERS) are ```text blocks; every fenced block names its language.

A command that runs until Ctrl-C says so ("Ctrl-C to stop", "Ctrl-C to exit"; the hardware
session: "arm streaming"): once it does, it gets one Ctrl-C and must exit 0 or 130. One that
waits for a browser gets a client on its Meshcat page first. A line ending in ``&`` runs in the
background until its block ends. No line may print a traceback. Two substitutions: the UR
emulator's address 127.0.0.1 (``emulate-ur``, ``--robot-ip 127.0.0.1``) becomes a loopback
address of this test's own, where the robot's fixed ports are free whatever else runs, and
``/tmp/`` a fresh folder of the test's own.
"""

import argparse
import contextlib
import os
import random
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from mirage_command import Command, wait_for

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "examples" / "README.md",
         *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs").glob("*/*.md")),
         *sorted((ROOT / "docs" / "results").glob("*/README.md"))]
NEEDS = re.compile(r"#.*\bneeds: (hardware|a headset|the network|minutes|hours)\s*$")
RUNNING = ("Ctrl-C to stop", "Ctrl-C to exit", "arm streaming")
LINE_TIMEOUT_S = 1200  # The longest command run as pasted, on a loaded 2-core machine.
STOP_S = 60  # One Ctrl-C to the exit, loaded.
CI_LINES = ("scripts/setup", ".venv/bin/python -m pytest")  # What .ci/run runs.


def _Fences(page: Path):
    return re.findall(r"^```(\w*)\n(.*?)^```", page.read_text(), flags=re.DOTALL | re.M)


def _Lines(body: str) -> list[str]:
    """The block's command lines: continuations and quotes across lines joined, blank and
    comment lines left out."""
    lines, pending = [], ""
    for line in body.replace("\\\n", " ").splitlines():
        pending = f"{pending}\n{line}" if pending else line
        try:
            shlex.split(pending, comments=True)
        except ValueError:  # A quote still open: the command goes on.
            continue
        if pending.strip() and not pending.strip().startswith("#"):
            lines.append(pending.strip())
        pending = ""
    return lines


BLOCKS = [(page, index, _Lines(body)) for page in PAGES
          for index, (language, body) in enumerate(_Fences(page)) if language == "bash"]
RESULTS = ROOT / "docs" / "results"
MARKED = [(page, line) for page, _, lines in BLOCKS for line in lines
          if NEEDS.search(line) or page.is_relative_to(RESULTS)]


def _Id(page: Path, index=None) -> str:
    return str(page.relative_to(ROOT)) + ("" if index is None else f":{index}")


def test_there_are_commands_of_each_kind():
    runnable = [line for _, _, lines in BLOCKS for line in lines
                if not NEEDS.search(line) and not line.startswith(CI_LINES)]
    assert len(runnable) >= 5 and len(MARKED) >= 5, (runnable, MARKED)


@pytest.mark.parametrize("page", PAGES, ids=_Id)
def test_every_fenced_block_names_its_language(page):
    unnamed = [body.splitlines()[0] for language, body in _Fences(page) if not language]
    assert not unnamed, f"{_Id(page)}: blocks without a language (bash, text, ...): {unnamed}"


def test_the_set_up_lines_are_what_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text()
    assert "scripts/setup && .venv/bin/python -m pytest" in ci
    setup = [line for _, _, lines in BLOCKS for line in lines if line.startswith(CI_LINES)]
    assert any(line.startswith("scripts/setup && .venv/bin/python -m pytest") for line in setup)


def _Words(line: str) -> list[str]:
    words = shlex.split(line, comments=True)
    while words and re.fullmatch(r"[A-Z_]+=.*", words[0]):  # VARIABLE=value in front.
        words.pop(0)
    return words


@pytest.mark.parametrize("page, line", MARKED, ids=[f"{_Id(p)}: {line[:60]}" for p, line in MARKED])
def test_a_marked_command_names_what_exists(page, line):
    """A marked line is not run, but its command, its flags and its script are real."""
    words = _Words(line)
    if words[0] in ("mirage", ".venv/bin/mirage"):
        from mirage_drake.cli.main import build_parser

        class Refused(Exception):
            pass

        parser = build_parser()
        for action in parser._actions:  # Subparsers raise instead of exiting.
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    sub.error = lambda message: (_ for _ in ()).throw(Refused(message))
        parser.error = lambda message: (_ for _ in ()).throw(Refused(message))
        try:
            parser.parse_args(words[1:])
        except Refused as refused:
            pytest.fail(f"{_Id(page)}: `{line}`: mirage refuses it: {refused}")
    elif words[0] in ("python", ".venv/bin/python") and words[1].endswith(".py"):
        script = ROOT / words[1]
        assert script.is_file(), f"{_Id(page)}: no {words[1]}"
        shown = subprocess.run([sys.executable, str(script), "--help"], cwd=ROOT, text=True,
                               capture_output=True, timeout=300, stdin=subprocess.DEVNULL)
        assert shown.returncode == 0, shown.stderr[-2000:]
        for flag in (w.split("=")[0] for w in words[2:] if w.startswith("--")):
            assert flag in shown.stdout, f"{_Id(page)}: {words[1]} has no {flag}"


def _Environment() -> dict:
    """This interpreter's bin first on PATH, so `mirage` is the package under test."""
    bin_dir = str(Path(sys.executable).parent)
    return {**os.environ, "PATH": bin_dir + os.pathsep + os.environ["PATH"]}


def _AsPasted(line: str, host: str, tmp: Path) -> tuple[str, bool]:
    """The line to give bash (without its comment), and whether it ends in ``&``."""
    command = re.sub(r"\s+#.*$", "", line).strip()
    background = command.endswith("&")
    command = command.rstrip("&").strip()
    if not (ROOT / ".venv" / "bin").is_dir():  # Set up elsewhere: this interpreter's venv.
        command = command.replace(".venv/bin/", str(Path(sys.executable).parent) + "/")
    if re.search(r"\bmirage emulate-ur\b", command) and "--host" not in command:
        command += f" --host {host}"
    command = command.replace("--robot-ip 127.0.0.1", f"--robot-ip {host}")
    command = re.sub(r"(?<![\w/])/tmp/", f"{tmp}/", command)
    return command, background


def _Run(command: str, background: bool) -> Command | None:
    """Runs ``command`` to its end, or until it says it runs until Ctrl-C (then one Ctrl-C,
    unless it is a background one: returned, to be stopped when its block ends)."""
    from websockets.sync.client import connect

    running = Command(shell=command, cwd=ROOT, env=_Environment())
    browser = contextlib.ExitStack()  # A websocket client on the Meshcat page, if needed.
    try:
        def said(*texts):
            return any(text in running.output for text in texts)

        def settled():
            return running.process.poll() is not None or said("waiting for a browser",
                                                               *RUNNING)
        assert wait_for(settled, LINE_TIMEOUT_S), f"`{command}`: no end:\n{running.output}"
        if running.process.poll() is None and said("waiting for a browser"):
            url = re.search(r"Meshcat: (http://\S+)", running.output).group(1)
            browser.enter_context(connect(url.replace("http://", "ws://"), open_timeout=60))
            assert wait_for(lambda: running.process.poll() is not None
                            or said("Ctrl-C to exit"), LINE_TIMEOUT_S), running.output
        if running.process.poll() is None:
            if background:
                return running
            running.interrupt()
            returncode = running.wait(STOP_S)
            assert returncode in (0, 130), f"`{command}` exited {returncode}:\n{running.output}"
        else:
            returncode = running.process.wait()
            assert returncode == 0, f"`{command}` exited {returncode}:\n{running.output}"
        assert "Traceback" not in running.output, f"`{command}`:\n{running.output}"
    finally:
        browser.close()
        if not background or running.process.poll() is not None:
            running.close()
    return None


RUNNABLE = [(page, index, [line for line in lines
                           if not NEEDS.search(line) and not line.startswith(CI_LINES)])
            for page, index, lines in BLOCKS if not page.is_relative_to(RESULTS)]
RUNNABLE = [(page, index, lines) for page, index, lines in RUNNABLE if lines]


@pytest.mark.parametrize("page, index, lines", RUNNABLE,
                         ids=[_Id(p, i) for p, i, _ in RUNNABLE])
def test_every_command_runs_as_pasted(page, index, lines, tmp_path):
    host = ".".join(["127", *(str(random.randint(1, 254)) for _ in range(3))])
    background = []
    try:
        for line in lines:
            command, in_background = _AsPasted(line, host, tmp_path)
            left = _Run(command, in_background)
            if left is not None:
                background.append(left)
    finally:
        for running in background:
            running.interrupt()
            returncode = running.wait(STOP_S)
            running.close()
            assert returncode in (0, 130), running.output
            assert "Traceback" not in running.output, running.output
