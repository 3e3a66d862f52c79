"""Shared signal helpers for the tuning tests (simulation only, no I/O)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal


def prbs(n: int, hold: int, amplitude: float, seed: int) -> np.ndarray:
    """A ±amplitude random binary sequence held ``hold`` samples: coloured, like a test-bed PRBS."""
    rng = np.random.default_rng(seed)
    levels = rng.choice([-amplitude, amplitude], size=n // hold + 1)
    return np.repeat(levels, hold)[:n]


def simulate(sys: control.TransferFunction, u: np.ndarray) -> np.ndarray:
    """Zero-initial-state response of a SISO discrete TF to ``u``."""
    num = np.asarray(sys.num[0][0], float)
    den = np.asarray(sys.den[0][0], float)
    b = np.concatenate([np.zeros(len(den) - len(num)), num])
    return signal.lfilter(b / den[0], den / den[0], u)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
