"""Shared fixtures: a default scenario and a station built once per test module, and an
emulated UR controller on ephemeral ports (its gripper on the URCap socket and Modbus RTU)."""

import pytest

from mirage_drake.scenario import LoadScenario
from mirage_drake.station import MakeStation


@pytest.fixture(scope="module")
def scenario():
    return LoadScenario()


@pytest.fixture(scope="module")
def station(scenario):
    return MakeStation(scenario)


@pytest.fixture
def emulator():
    """A ``UrEmulator`` in this process on ephemeral ports: never the robot's standard ones,
    which a ur-rtde test (or a CI run beside this one) may hold."""
    from mirage_drake.hardware.ur_emulator import UrEmulator

    ports = {"rtde_port": 0, "dashboard_port": 0, "script_ports": (0, 0, 0), "gripper_port": 0,
             "rs485_port": 0}
    with UrEmulator(**ports, gripper_activation_time=0.2) as emulator:
        yield emulator
