"""``mirage diagram``: a picture of the teleop diagram, as Graphviz text or an SVG/PNG.

Drake writes the graph (``System.GetGraphvizString``); Graphviz's ``dot`` draws it.
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram

from mirage_drake.core.errors import MirageError

SOURCES = ("simulated", "meshcat", "network", "replay")
PICTURE_FORMATS = {".dot": None, ".gv": None, ".svg": "svg", ".png": "png", ".pdf": "pdf"}


def MakeDiagramForPicture(scenario, source: str, closing: contextlib.ExitStack, *,
                          replay: Path | None = None) -> Diagram:
    """The teleop diagram of ``scenario.teleop.condition`` with the operator source ``source``
    (a name of ``OPERATOR_SOURCES``), built by ``MakeOperatorSource`` as every command builds
    it (servers it opens are closed by ``closing``; nothing is run)."""
    from dataclasses import replace

    from mirage_drake.scenario import OPERATOR_SOURCES
    from mirage_drake.station.operator_source import MakeOperatorSource
    from mirage_drake.station.teleop import MakeTeleopDiagram

    if source not in OPERATOR_SOURCES:
        raise MirageError(f"Unknown operator source {source!r}; choose from {SOURCES}.")
    config = OPERATOR_SOURCES[source]()
    if source == "network":  # Only drawn: no headset will connect.
        config = replace(config, token="picture-only")
    if source == "replay":
        if replay is None:
            raise MirageError("--source replay needs --replay FILE.mcap (a mirage sim --record "
                              "or mirage teleop recording).")
        config = replace(config, recording=str(replay))
    scenario = replace(scenario, operator=config)  # A copy: the caller's is not changed.
    meshcat = None
    if source == "meshcat":
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    system = MakeOperatorSource(scenario, meshcat, closing=closing)
    return MakeTeleopDiagram(scenario, meshcat, system)


def WriteDiagramPicture(diagram: Diagram, out: Path, max_depth: int | None = 1) -> Path:
    """Writes ``diagram`` to ``out``: Graphviz text for .dot/.gv, drawn by ``dot`` for
    .svg/.png/.pdf. ``max_depth`` levels of subsystems are opened (None: all)."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in PICTURE_FORMATS:
        raise MirageError(f"Cannot write a diagram picture as {out.name!r}: use one of "
                          f"{', '.join(PICTURE_FORMATS)}.")
    text = diagram.GetGraphvizString(max_depth=max_depth)
    out.parent.mkdir(parents=True, exist_ok=True)
    fmt = PICTURE_FORMATS[suffix]
    if fmt is None:
        out.write_text(text)
        return out
    dot = shutil.which("dot")
    if dot is None:
        raise MirageError(f"Drawing {out.name} needs Graphviz's dot, which is not installed "
                          "(apt-get install graphviz, or scripts/setup as root); or write "
                          f"{out.with_suffix('.dot').name} and draw it elsewhere.")
    result = subprocess.run([dot, f"-T{fmt}", "-o", str(out)], input=text.encode(),
                            capture_output=True, timeout=120)
    if result.returncode != 0:
        raise MirageError(f"dot could not draw {out}: {result.stderr.decode().strip()}")
    return out
