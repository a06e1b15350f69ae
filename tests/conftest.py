"""Shared fixtures: a default scenario and a station built once per test module, and an
emulated UR controller on ephemeral ports (its gripper on the URCap socket and Modbus RTU), and
listeners that accept and never answer."""

import pytest

from mirage_drake.scenario import LoadScenario
from mirage_drake.station.simulated import MakeStation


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
    from mirage_drake.hardware.emulator import UrEmulator

    ports = {"rtde_port": 0, "dashboard_port": 0, "script_ports": (0, 0, 0), "gripper_port": 0,
             "rs485_port": 0}
    with UrEmulator(**ports, gripper_activation_time=0.2) as emulator:
        yield emulator


def _random_loopback_host() -> str:
    import random

    return ".".join(["127", *(str(random.randint(1, 254)) for _ in range(3))])


@pytest.fixture
def loopback_host() -> str:
    """A loopback address of this test's own (127.x.y.z, never 127.0.0.1): ur-rtde fixes the
    robot's ports but not its address, so an emulator there never meets another run's."""
    return _random_loopback_host()


@pytest.fixture
def silent_listener():
    """``silent_listener(*ports, host=None)`` listens on ``ports`` (0: an ephemeral one) and
    never answers: the kernel completes each connection, nothing is read or sent (a controller
    that accepts and stays silent). Without ``host`` it takes a loopback address of its own
    (127.x.y.z), where the robot's fixed ports are free whatever else runs on 127.0.0.1.
    Returns ``(host, bound ports)``; everything closes after the test."""
    import socket

    sockets = []

    def listen(*ports, host=None):
        for _ in range(20):
            address = host or _random_loopback_host()
            bound = []
            try:
                for port in ports:
                    s = socket.socket()
                    bound.append(s)
                    s.bind((address, port))
                    s.listen(16)
            except OSError:
                for s in bound:
                    s.close()
                if host is not None:
                    raise
                continue
            sockets.extend(bound)
            return address, [s.getsockname()[1] for s in bound]
        raise RuntimeError("no free loopback address for a silent listener")

    yield listen
    for s in sockets:
        s.close()
