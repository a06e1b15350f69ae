"""What several groups of ``mirage`` commands share: the scenario flags and loading it with them
(``--scenario``, ``--seed``, ``--condition``), the Meshcat flags, the server and its HTML replay,
the real-time loop of ``mirage view`` and ``mirage teleop``, and where runs go (``--workers``,
``--ray``) for ``mirage dataset``, ``mirage study`` and ``mirage sweep``."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from mirage_drake.core.conditions import CONDITIONS
from mirage_drake.core.errors import MirageError


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, help="scenario YAML file, or a packaged one by "
                        "name: default, clutter6, clutter8 (default: default)")
    parser.add_argument("--seed", type=int, help="seed for the cube placement (overrides file)")


def add_condition_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--condition", choices=CONDITIONS, default="baseline",
                        help="the paper's condition (default: baseline)")


def add_duration_argument(parser: argparse.ArgumentParser,
                          help: str = "simulated seconds to run (default: until Ctrl-C)") -> None:
    parser.add_argument("--duration", type=float, help=help)


def add_meshcat_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, help="Meshcat port (default: first free from 7000)")
    parser.add_argument("--contact-forces", action="store_true",
                        help="draw contact forces as arrows in Meshcat (the simulated station; "
                        "visualization.publish_contacts)")
    parser.add_argument("--html", type=Path,
                        help="write a self-contained HTML replay of the run to this file")


# What a live command (view, teleop, hardware) loads over the scenario: a person is watching
# or driving, so the simulator keeps real time.
LIVE = {"simulator": {"target_realtime_rate": 1.0}}


def load_scenario(args, **overrides):
    """The scenario of ``--scenario`` with the command's flags (``--seed``, ``--contact-forces``
    and ``overrides``, e.g. ``**LIVE``) applied while loading: nothing changes it afterwards."""
    from mirage_drake.scenario import LoadScenario

    flags = {}
    if args.seed is not None:
        flags["seed"] = args.seed
    if getattr(args, "contact_forces", False):
        flags["visualization"] = {"publish_contacts": True}
    # Without --scenario, LoadScenario starts from the packaged default.
    return LoadScenario(filename=args.scenario or None, overrides=_Merged(flags, overrides))


def tagged_override(current, kind: type, **fields):
    """A choice of ``kind`` for ``load_scenario``'s overrides (a ``Tagged``): the file's values
    where the file already chose that kind (``current``), else the kind's defaults, then
    ``fields``."""
    from dataclasses import asdict

    from mirage_drake.core.yaml_schema import Tagged

    values = asdict(current) if isinstance(current, kind) else asdict(kind())
    values.update(fields)
    return Tagged(kind.__name__, values)


def _Merged(base: dict, extra: dict) -> dict:
    """``extra`` over ``base``, nested mappings merged."""
    merged = dict(base)
    for key, value in extra.items():
        both = isinstance(value, dict) and isinstance(merged.get(key), dict)
        merged[key] = _Merged(merged[key], value) if both else value
    return merged


def add_execution_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1,
                       help="runs at once in a local process pool (default 1: in this process)")
    where.add_argument("--ray", metavar="auto|ADDRESS",
                       help="run on Ray: 'auto' starts a local cluster, or a cluster address "
                       "(needs the ray extra)")


def execution(args) -> dict:
    import os

    if args.ray is not None:  # A local Ray cluster gets every core.
        return {"workers": os.cpu_count() or 1, "ray": args.ray}
    return {"workers": args.workers, "ray": None}


def make_meshcat(args):
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    if args.port is not None:
        params.port = args.port
    try:
        meshcat = Meshcat(params)
    except RuntimeError as e:
        raise MirageError(f"Cannot start Meshcat on port {args.port}: {e}. "
                          "Pick another port with --port.") from e
    return meshcat


def write_html(meshcat, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)


@contextlib.contextmanager
def replay_to_html(meshcat, html: Path | None, replay_in_browser: bool = False):
    """Records what Meshcat shows inside the block and, if asked, writes it as HTML;
    ``replay_in_browser`` also records without ``html``, for the page's animation controls (a
    task run: bounded). A live session records only for ``html``: its recording grows with
    every frame and is sent whole at the end, so an hour of it would hold up the stop."""
    if meshcat is None or not (html or replay_in_browser):
        yield
        return
    meshcat.StartRecording()
    try:
        yield
    finally:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        if html:
            write_html(meshcat, html)


def run_live(simulator, duration, status=None, realtime_priority: int = 0) -> None:
    """The live loop (``session/live_loop.py``) until ``duration`` or Ctrl-C, updating
    ``status`` (a TeleopStatusLine) as it goes."""
    from mirage_drake.session.live_loop import RunLive

    try:
        RunLive(simulator, duration, realtime_priority=realtime_priority,
                on_step=None if status is None else status.Update)
    finally:
        if status is not None:
            status.Finish()
