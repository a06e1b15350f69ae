"""Shared fixtures: a default scenario and a station built once per test module."""

import pytest

from mirage_drake.scenario import LoadScenario
from mirage_drake.station import MakeStation


@pytest.fixture(scope="module")
def scenario():
    return LoadScenario()


@pytest.fixture(scope="module")
def station(scenario):
    return MakeStation(scenario)
