"""Shared factories for the test tiers (unit, module, system)."""

import numpy as np
import pytest

from avoid.detectors import DETECTORS

FAMILY_SPECS = [f"{name}:train=8,guard=2" if "train" in family.params else name
                for name, family in DETECTORS.items()]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def rayleigh_profiles(rng, frames=50, bins=128, scale=1.0):
    """Magnitudes of complex Gaussian noise: the thermal-noise floor of a range profile."""
    z = rng.normal(size=(frames, bins)) + 1j * rng.normal(size=(frames, bins))
    return scale * np.abs(z) / np.sqrt(2.0)
