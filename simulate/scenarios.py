"""The tuning experiments the simulator flies, by name (importable without numerics: the CLI lists them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["SCENARIOS", "Scenario"]


@dataclass(frozen=True)
class Scenario:
    """One kind of tuning experiment.

    Attributes
    ----------
    name, description : str
    loop : str
        The loop pair it tunes (``pitch-attitude`` or ``x-position``).
    kind : str
        ``open-loop``, ``closed-loop-input`` or ``closed-loop-reference``; ``ordinary`` for a
        flight with no experiment (what a field check reads).
    excitation_at : str
        Where the excitation enters: ``torque``, ``rate_setpoint`` or ``pitch_setpoint``.
    signal : str
        ``prbs`` or ``steps``.
    amplitude : float
        PRBS level or step height (normalised torque, rad/s or rad).
    hold : float
        Seconds a PRBS level (or a step) is held.
    duration : float
        Seconds of excitation; the log has 2 s of hover before and after (``simulate_flight``'s ``lead``).
    controllers : bool
        Whether PX4's rate and attitude controllers fly the aircraft.
    mocap : bool
        Whether a motion-capture bag is recorded alongside.
    """

    name: str
    description: str
    loop: str
    kind: str
    excitation_at: str
    signal: str
    amplitude: float
    hold: float
    duration: float
    controllers: bool = True
    mocap: bool = False


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "testbed-open-loop",
            "test bed, controllers off, PRBS pitching moment (thesis 6.1.1)",
            "pitch-attitude",
            "open-loop",
            "torque",
            "prbs",
            0.05,
            0.012,  # 3 samples at 250 Hz
            60.0,
            controllers=False,
        ),
        Scenario(
            "inflight-torque",
            "hover with PX4's attitude and rate loops, PRBS added to the pitch torque (thesis 6.2.1)",
            "pitch-attitude",
            "closed-loop-input",
            "torque",
            "prbs",
            0.03,
            0.02,
            60.0,
        ),
        Scenario(
            "inflight-rate-setpoint",
            "hover with PX4's loops, a step train added to the pitch-rate setpoint (PX4 autotune style)",
            "pitch-attitude",
            "closed-loop-reference",
            "rate_setpoint",
            "steps",
            0.5,
            0.2,
            40.0,
        ),
        Scenario(
            "position-open-loop",
            "hover with the attitude loops, position loops off, PRBS ±5° pitch setpoint, mocap bag (thesis 6.3.1)",
            "x-position",
            "open-loop",
            "pitch_setpoint",
            "prbs",
            math.radians(5.0),
            0.5,
            20.0,
            mocap=True,
        ),
        Scenario(
            "pilot-pitch",
            "an ordinary flight: a pilot's pitch stick (±8° attitude setpoints held 0.4 s), nothing injected",
            "pitch-attitude",
            "ordinary",
            "pitch_setpoint",
            "prbs",
            math.radians(8.0),
            0.4,
            60.0,
        ),
    )
}

