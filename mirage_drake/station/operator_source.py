"""The one place an operator source is built: ``MakeOperatorSource(scenario, meshcat)``.

``scenario.operator`` says who drives (a YAML tag): the Meshcat keyboard or a gamepad
(``!MeshcatKeyboardSource``), a headset over the network with its WebXR page
(``!NetworkHeadsetSource``), a recording played again (``!ReplaySource``) or the simulated
operator (``!SimulatedOperatorSource``). Every command and example that needs a source takes it
from here, so each kind is built, checked and explained in one way.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat

from mirage_drake.core.errors import MirageError
from mirage_drake.network.gateway import HttpsHeadsetGateway
from mirage_drake.network.server import WebXRPageServer
from mirage_drake.operator_model.profile import LoadOperatorProfile, ParticipantProfile
from mirage_drake.scenario import (
    MeshcatKeyboardSource,
    NetworkHeadsetSource,
    ReplaySource,
    Scenario,
    SimulatedOperatorSource,
)
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource
from mirage_drake.systems.network_operator_source import NetworkOperatorSource
from mirage_drake.systems.replay_operator_source import ReplayOperatorSource
from mirage_drake.systems.simulated_operator import SimulatedOperator

__all__ = ["MakeOperatorSource", "MakeSimulatedOperator"]


def _Quiet(line: str) -> None:
    del line


def MakeOperatorSource(scenario: Scenario, meshcat: Meshcat | None = None, *,
                       closing: contextlib.ExitStack | None = None,
                       say: Callable[[str], None] = _Quiet):
    """The operator source ``scenario.operator`` names, a System with an ``operator_input``
    output for ``MakeTeleopDiagram``.

    Args:
        scenario: From ``LoadScenario``; its ``operator`` section.
        meshcat: The page the keyboard source reads (needed for it) and the headset page
            shows.
        closing: Servers a network source starts (the headset's WebSocket, the WebXR page,
            the HTTPS gateway) are closed by it, explicitly, before the interpreter shuts down
            (a connected headset would otherwise be closed by a finalizer at exit). Without it,
            close them with the source's ``Close``.
        say: Where what the operator must do goes (the keys, the page's address), one line
            at a time; nothing by default.

    Raises:
        MirageError: a keyboard source without a Meshcat, a network source without a token,
            a replay without a recording, an HTTPS page without its certificate.
    """
    config = scenario.operator
    if isinstance(config, SimulatedOperatorSource):
        return MakeSimulatedOperator(scenario, config.profile)
    if isinstance(config, ReplaySource):
        if not config.recording:
            raise MirageError("A replay needs its recording: operator.recording (--replay "
                              "FILE.mcap), a mirage sim --record or mirage teleop recording.")
        return ReplayOperatorSource(str(config.recording))
    if isinstance(config, NetworkHeadsetSource):
        return _MakeHeadsetSource(scenario, config, meshcat, closing, say)
    if not isinstance(config, MeshcatKeyboardSource):
        raise MirageError(f"Unknown operator source {type(config).__name__}.")
    if meshcat is None:
        raise MirageError("The Meshcat keyboard source needs a Meshcat: pass meshcat=..., or "
                          "choose another operator source (operator: !SimulatedOperatorSource, "
                          "a ScriptedOperatorSource as source=...).")
    source = MeshcatTeleopSource(meshcat, calibration=HeadsetCalibration(scenario))
    say("Open the Meshcat page, click into it, and drive with the keys in its control panel:")
    for name in source.button_names:
        say(f"  {name}")
    say("or a gamepad: left stick moves, right stick up/down and yaw, right bumper = clutch, "
        "A = grasp.")
    return source


def _MakeHeadsetSource(scenario: Scenario, config: NetworkHeadsetSource, meshcat, closing,
                       say) -> NetworkOperatorSource:
    if not config.token:
        raise MirageError("The network headset source needs a token (operator.token, --token): "
                          "the shared secret the headset app sends in its hello.")
    https = (config.https_cert, config.https_key, config.https_address)
    if any(https) and not all(https):
        raise MirageError("HTTPS needs --https-cert, --https-key and --https-address together "
                          "(README: the headset page over HTTPS).")
    closing = closing if closing is not None else contextlib.ExitStack()
    source = NetworkOperatorSource(config.host, config.headset_port, token=config.token,
                                   control_lease_s=config.control_lease_s)
    closing.callback(source.Close)
    page = WebXRPageServer(config.host, config.page_port)
    closing.callback(page.Close)
    meshcat_url = meshcat.web_url() if meshcat is not None else ""
    camera = scenario.camera
    say(f"Headset server: {source.url} (protocol: docs/headset_protocol.md)")
    say("WebXR page (the scene in VR, and the stream): " + page.page_url(
        source.url, config.token, meshcat_url=meshcat_url, eye=camera.eye_position,
        target=camera.target_position))
    ports = [page.port, source.port] + ([meshcat.port()] if meshcat is not None else [])
    say("  a Quest over USB: " + "; ".join(f"adb reverse tcp:{p} tcp:{p}" for p in ports))
    if all(https):
        gateway = HttpsHeadsetGateway(source.url, meshcat_url, certfile=str(config.https_cert),
                                      keyfile=str(config.https_key), port=config.https_port)
        closing.callback(gateway.Close)
        say("Headset page over HTTPS: " + gateway.page_url(
            config.https_address, config.token, eye=camera.eye_position,
            target=camera.target_position))
    return source


def MakeSimulatedOperator(scenario: Scenario, operator: str | Path = "expert",
                          operator_seed: np.random.SeedSequence | None = None,
                          participant_seed: int | None = None) -> SimulatedOperator:
    """The task's SimulatedOperator: a participant drawn from the ``operator`` profile (a name
    or a YAML file), seeded by ``operator_seed`` (default: from ``scenario.seed``, as RunTask
    seeds it); ``participant_seed`` draws the participant (default: from ``operator_seed``)."""
    if operator_seed is None:
        operator_seed = np.random.SeedSequence(scenario.seed).spawn(3)[1]
    if participant_seed is None:
        participant_seed = int(operator_seed.generate_state(1)[0])
    profile = ParticipantProfile(LoadOperatorProfile(operator), int(participant_seed))
    return SimulatedOperator(
        profile, calibration=HeadsetCalibration(scenario), k_m=scenario.teleop.mapping.k_m,
        eye_position_R=np.asarray(scenario.camera.eye_position),
        seed=int(operator_seed.generate_state(1)[0]),
        grasp_height=scenario.teleop.grasp.grasp_height,
        headset_rate=scenario.teleop.headset_rate)
