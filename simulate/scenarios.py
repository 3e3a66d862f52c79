"""The tuning experiments the simulator flies, by name (importable without numerics: the CLI lists them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["SCENARIOS", "SYSTEMID_SCENARIOS", "Scenario", "SystemIdScenario"]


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


@dataclass(frozen=True)
class SystemIdScenario:
    """One ArduCopter SYSTEMID flight (:mod:`simulate.arducopter`): the ``SID_AXIS`` flown, its chirp
    magnitude (in the axis's units: normalised at the mixer, deg/s on the rate target, degrees on the
    angle), and the experiment kind ddtune tunes it as."""

    name: str
    description: str
    sid_axis: int  # 0: no SYSTEMID (an ordinary hover)
    magnitude: float
    kind: str
    loop: str = "pitch-attitude"


SYSTEMID_SCENARIOS: dict[str, SystemIdScenario] = {
    s.name: s
    for s in (
        SystemIdScenario(
            "systemid-mixer", "ArduCopter SYSTEMID, SID_AXIS 11: a chirp at the pitch mixer", 11, 0.05,
            "closed-loop-input",
        ),
        SystemIdScenario(
            "systemid-rate", "ArduCopter SYSTEMID, SID_AXIS 8: a chirp on the pitch-rate target", 8, 30.0,
            "closed-loop-reference",
        ),
        SystemIdScenario(
            "systemid-angle", "ArduCopter SYSTEMID, SID_AXIS 5: a chirp on the pitch angle (recovery, no FF)", 5,
            3.0, "closed-loop-reference",
        ),
        SystemIdScenario("arducopter-hover", "ArduCopter hovering in ALT_HOLD, no SYSTEMID", 0, 0.0, "ordinary"),
    )
}  # fmt: skip
