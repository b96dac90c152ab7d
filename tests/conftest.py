"""Shared fixtures. Every random generator in the tests is seeded."""

import numpy as np
import pytest

from rov_hil.config import load_vehicle
from rov_hil.model import VehicleModel


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle("bluerov2_heavy")


@pytest.fixture(scope="session")
def model(vehicle):
    return VehicleModel(vehicle.params)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
