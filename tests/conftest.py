"""Shared factories for the test tiers (unit, module, system), and the ``system`` marker."""

from pathlib import Path

import numpy as np
import pytest

from avoid.detectors import DETECTORS

#: The folders whose every test is marked ``system`` (real processes, sockets, PTYs, whole
#: simulated flights, a real autopilot): `make test-fast` leaves them out (-m "not system").
SYSTEM_TIERS = ("system", "faults", "sitl")
_TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    system = [_TESTS / tier for tier in SYSTEM_TIERS]
    for item in items:
        if any(item.path.resolve().is_relative_to(folder) for folder in system):
            item.add_marker(pytest.mark.system)


FAMILY_SPECS = [
    f"{name}:train=8,guard=2" if "train" in family.params else name
    for name, family in DETECTORS.items()
]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def rayleigh_profiles(rng, frames=50, bins=128, scale=1.0):
    """Magnitudes of complex Gaussian noise: the thermal-noise floor of a range profile."""
    z = rng.normal(size=(frames, bins)) + 1j * rng.normal(size=(frames, bins))
    return scale * np.abs(z) / np.sqrt(2.0)
