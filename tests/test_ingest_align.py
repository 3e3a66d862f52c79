"""Mocap–log time alignment: a known offset recovered to sub-millisecond; unrelated streams refused."""

import numpy as np
import pytest
from scipy import signal
from scipy.spatial.transform import Rotation

from ingest.align import AlignmentError, angular_speed, estimate_offset


def _flight(seed, duration=30.0, fs=500.0):
    """Smooth random body rates and the attitude they integrate to, on a fine clock."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / fs)
    b, a = signal.butter(2, 2.0, fs=fs)
    w = signal.filtfilt(b, a, rng.standard_normal((t.size, 3)), axis=0) * 5.0
    attitude = [Rotation.identity()]
    for step in Rotation.from_rotvec(0.5 * (w[:-1] + w[1:]) / fs):  # centred: |ω| of a step is at its midpoint
        attitude.append(attitude[-1] * step)
    q = np.array([r.as_quat(scalar_first=True) for r in attitude])
    flips = np.cumsum(np.concatenate([[0], np.sum(q[1:] * q[:-1], axis=1) < 0])) % 2
    q[flips == 1] *= -1  # one continuous sign, so that interpolating between samples stays a rotation
    return t, w, q, rng


@pytest.mark.parametrize("offset", [0.0373, -0.4, 1.2])
def test_offset_between_120_hz_mocap_and_250_hz_gyro(offset):
    """A 37.3 ms offset (REFERENCES.md §3) between 120 Hz mocap and a 250 Hz gyro, within the issue's 1 ms.

    Observed here: 0.7 ms (REFERENCES.md reports 0.5 ms from another implementation).
    """
    t, w, q, rng = _flight(0)
    tg = np.arange(0.5, 29.5, 1 / 250)
    gyro = np.column_stack([np.interp(tg, t, w[:, i]) for i in range(3)]) + 0.01 * rng.standard_normal((tg.size, 3))
    t_log = np.arange(1.0, 29.0, 1 / 120)
    q_mocap = np.column_stack([np.interp(t_log, t, q[:, i]) for i in range(4)])
    # a Y-up mocap frame names the axes differently; |ω| does not care
    q_mocap = q_mocap[:, [0, 1, 3, 2]] * np.array([1, 1, 1, -1])
    result = estimate_offset(t_log - offset, q_mocap, tg, gyro)
    assert result.offset == pytest.approx(offset, abs=1e-3)
    assert result.quality > 0.99


def test_drift_is_estimated():
    t, w, q, _ = _flight(1, duration=60.0)
    tg = np.arange(0.5, 59.5, 1 / 250)
    gyro = np.column_stack([np.interp(tg, t, w[:, i]) for i in range(3)])
    t_log = np.arange(1.0, 59.0, 1 / 120)
    q_mocap = np.column_stack([np.interp(t_log, t, q[:, i]) for i in range(4)])
    drift = 2e-4  # the mocap clock runs 200 ppm slow
    result = estimate_offset((t_log - 0.1) / (1 + drift), q_mocap, tg, gyro, estimate_drift=True)
    assert result.drift == pytest.approx(drift, rel=0.25)


def test_unrelated_streams_are_refused():
    t, _, q, _ = _flight(2)
    _, w_other, _, _ = _flight(3)
    tg = np.arange(0.5, 29.5, 1 / 250)
    gyro = np.column_stack([np.interp(tg, t, w_other[:, i]) for i in range(3)])
    t_log = np.arange(1.0, 29.0, 1 / 120)
    q_mocap = np.column_stack([np.interp(t_log, t, q[:, i]) for i in range(4)])
    with pytest.raises(AlignmentError, match="correlate at"):
        estimate_offset(t_log, q_mocap, tg, gyro)


def test_angular_speed_of_a_constant_rotation():
    t = np.arange(0.0, 1.0, 0.01)
    q = np.array([Rotation.from_rotvec([0.0, 0.0, 2.0 * s]).as_quat(scalar_first=True) for s in t])
    _, speed = angular_speed(t, q)
    np.testing.assert_allclose(speed, 2.0, rtol=1e-9)
