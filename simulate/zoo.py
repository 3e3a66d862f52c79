"""A zoo of multirotors unlike one another: the aircraft ddtune's tuning must hold on, not only plant (6.5).

Each aircraft is a pitch-rate plant from normalised torque (τ ∈ [−1, 1], full authority at 1):

    G(s) = b / (s + a) · 1 / (τ_m·s + 1) · e^{−s·d} · R(s)

with ``b`` the angular acceleration at full torque [rad/s²] (torque over inertia), ``a`` the
aerodynamic damping [1/s] (rotor drag and ducts: near 0 on a heavy camera quad, large on a
ducted whoop), ``τ_m`` the motor lag [s] (ESC and rotor inertia: 10 ms on a 3-inch, 80 ms on
slow 15-inch motors), ``d`` the delay [s] (gyro filtering, scheduling, the ESC protocol) and
``R`` an optional lightly damped frame mode (a resonance over an anti-resonance, unit DC gain),
as a long-armed coaxial frame shows. The figures (mass, prop size, b from motor thrust × arm
over inertia) are typical of each class, not one product's. The thesis's identified ANT-1 plant
(6.5) is the zoo's ninth member, the only one that sits on the thesis's test bed as identified.

Every aircraft flies stabilising but untuned gains (:meth:`Aircraft.untuned_rate_gains`): the
fastest rate-loop crossover up to 20 rad/s at which PX4's law with its 30 Hz D filter keeps a
45° phase margin, with the PI zero a fifth of the way up — what a user's airframe default, not a
tuning, gives.

Examples
--------
>>> from simulate import zoo
>>> fleet = zoo.AIRCRAFT.values()
>>> len(fleet), min(a.prop_inch for a in fleet), max(a.prop_inch for a in fleet), max(a.mass_kg for a in fleet)
(9, 3.0, 15.0, 10.0)
>>> racer = zoo.AIRCRAFT["racer-5in"]
>>> G = racer.plant(0.004)
>>> G.dt, racer.delay_samples(0.004)
(0.004, 2)
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import control
import numpy as np

from tuning import controllers, px4, validate

from .arducopter import SYSTEMID_SCENARIOS, write_systemid_log
from .flight import DEFAULT_PARAMETERS
from .logs import write_scenario
from .scenarios import SCENARIOS, Scenario

__all__ = [
    "AIRCRAFT",
    "ARDUPILOT_EXPERIMENTS",
    "PX4_EXPERIMENTS",
    "Aircraft",
    "fly_ardupilot",
    "fly_px4",
    "zoo_scenario",
]

_TS = 0.004  # PX4's IMU_GYRO_RATEMAX = 250 Hz in the simulator, ArduCopter's SCHED_LOOP_RATE 250 too
_TARGET_CROSSOVER = 20.0  # rad/s: the untuned loops' crossover, where the plant allows it
_UNTUNED_PHASE_MARGIN = 45.0  # degrees
_THESIS_GAINS = tuple(float(DEFAULT_PARAMETERS[f"MC_PITCHRATE_{k}"]) for k in "PID")
_THESIS_DC_GAIN = 4.5  # plant (6.5)'s
_RATE_RMS = 0.25  # rad/s: the pitch-rate excursion a torque PRBS is sized to give (well above gyro noise)


@dataclass(frozen=True, eq=False)
class Aircraft:
    """One multirotor's pitch axis: its torque → rate plant and what it flies.

    Attributes
    ----------
    name, description : str
    prop_inch, mass_kg : float
        Prop diameter [inch] and take-off mass [kg] of the class.
    accel : float
        b: angular acceleration at full normalised torque [rad/s²].
    damping : float
        a: aerodynamic rate damping [1/s].
    motor_lag : float
        τ_m: the motors' first-order time constant [s].
    delay : float
        d: pure delay from torque command to gyro [s] (rounded to whole samples).
    frame_mode : (float, float) or None
        (ω [rad/s], ζ) of a lightly damped frame resonance, or None.
    testbed : bool
        Whether the aircraft can be identified on a test bed with its controllers off: only a plant
        damped enough that a torque PRBS moves the rate well above gyro noise while the angle stays
        within a gimbal's travel (a near-integrator wanders off: its DC gain b/a is over 100).
    identified : control.TransferFunction or None
        A discrete plant identified on a real aircraft (plant (6.5)), used instead of the formula.
    """

    name: str
    description: str
    prop_inch: float
    mass_kg: float
    accel: float
    damping: float
    motor_lag: float
    delay: float
    frame_mode: tuple[float, float] | None = None
    testbed: bool = False
    identified: control.TransferFunction | None = None

    def delay_samples(self, Ts: float = _TS) -> int:
        """The delay d in whole samples of ``Ts``."""
        return round(self.delay / Ts)

    def plant(self, Ts: float = _TS) -> control.TransferFunction:
        """The discrete torque → pitch-rate plant at ``Ts`` (ZOH, then the delay in samples)."""
        if self.identified is not None:
            return self.identified if np.isclose(Ts, float(self.identified.dt)) else px4.thesis_pitch_plant(Ts)
        return _plant(self, float(Ts))

    def untuned_rate_gains(self, Ts: float = _TS) -> tuple[float, float, float]:
        """(P, I, D) of PX4's rate law: the fastest crossover ≤ 20 rad/s with a 45° phase margin, D at zero.

        The thesis's aircraft flies the simulator's gains for plant (6.5) (:data:`simulate.flight.DEFAULT_PARAMETERS`).
        """
        if self.identified is not None:
            return _THESIS_GAINS
        return _untuned(self, float(Ts))

    def attitude_p(self, Ts: float = _TS) -> float:
        """An untuned attitude P: a quarter of the rate loop's crossover (at most PX4's default 6.5)."""
        if self.identified is not None:
            return float(DEFAULT_PARAMETERS["MC_PITCH_P"])
        figures = validate.loop_figures(self.plant(Ts), _px4_family(Ts), self.untuned_rate_gains(Ts))
        return round(float(min(6.5, max(1.0, 0.25 * figures.crossover))), 2)

    def px4_parameters(self, Ts: float = _TS) -> dict[str, float]:
        """The PX4 parameters the aircraft flies (pitch rate and attitude; the rest PX4's defaults)."""
        p, i, d = self.untuned_rate_gains(Ts)
        return {"MC_PITCHRATE_P": p, "MC_PITCHRATE_I": i, "MC_PITCHRATE_D": d, "MC_PITCH_P": self.attitude_p(Ts)}

    def ardupilot_parameters(self, Ts: float = _TS) -> dict[str, float]:
        """The ArduCopter parameters it flies: the same untuned gains in AC_PID's names."""
        p, i, d = self.untuned_rate_gains(Ts)
        return {"ATC_RAT_PIT_P": p, "ATC_RAT_PIT_I": i, "ATC_RAT_PIT_D": d, "ATC_ANG_PIT_P": self.attitude_p(Ts)}

    def torque_amplitude(self, Ts: float = _TS) -> float:
        """A torque PRBS level (normalised) that moves the pitch rate by about 0.25 rad/s RMS in its loop.

        The thesis's aircraft keeps the thesis's experiment (:data:`simulate.scenarios.SCENARIOS`).
        """
        if self.identified is not None:
            return SCENARIOS["inflight-torque"].amplitude
        return _amplitude(self, float(Ts))


def _rate_loop_sensitivity(aircraft: Aircraft, Ts: float) -> control.TransferFunction:
    """τ_excitation → q in the untuned rate loop (attitude loop left out: it acts well below)."""
    G = aircraft.plant(Ts)
    fam = _px4_family(Ts)
    (_, Dc), (Ny, _) = fam.paths(list(aircraft.untuned_rate_gains(Ts)))
    K = control.tf(Ny, Dc, Ts)
    return control.feedback(G, K)


@cache
def _amplitude(aircraft: Aircraft, Ts: float) -> float:
    # the response of the loop to a unit PRBS held 5 samples (the torque experiment's hold), by its impulse response
    S = _rate_loop_sensitivity(aircraft, Ts)
    _, h = control.impulse_response(S, T=np.arange(0, 4.0, Ts))
    h = Ts * np.squeeze(h)  # python-control scales a discrete impulse by 1/Ts (a continuous impulse's area)
    hold = 5
    power = np.sum(np.convolve(h, np.ones(hold)) ** 2) / hold  # E[q²] for ±1 levels held 5 samples
    return float(np.clip(_RATE_RMS / np.sqrt(power), 0.002, 0.3))


@cache
def _plant(aircraft: Aircraft, Ts: float) -> control.TransferFunction:
    s = control.tf("s")
    G = aircraft.accel / (s + aircraft.damping) / (aircraft.motor_lag * s + 1)
    if aircraft.frame_mode is not None:
        w, zeta = aircraft.frame_mode
        wz = 1.2 * w  # the anti-resonance above: the mode shows as a peak, then a dip, in the gyro
        G = G * (w**2 / wz**2) * (s**2 + 2 * 0.15 * wz * s + wz**2) / (s**2 + 2 * zeta * w * s + w**2)
    Gd = control.c2d(control.ss(G), Ts, method="zoh")
    Gd = control.ss2tf(Gd)
    num = np.trim_zeros(np.atleast_1d(np.squeeze(Gd.num[0][0])), "f")
    den = np.atleast_1d(np.squeeze(Gd.den[0][0]))
    den = np.concatenate([den, np.zeros(aircraft.delay_samples(Ts))])
    return control.tf(num, den, Ts)


def _dc_gain(aircraft: Aircraft) -> float:
    return float(np.real(aircraft.plant().dcgain()))


def _px4_family(Ts: float):
    return controllers.px4_rate(Ts, d_filter=30.0)


@cache
def _untuned(aircraft: Aircraft, Ts: float) -> tuple[float, float, float]:
    G = aircraft.plant(Ts)
    fam = _px4_family(Ts)

    best = None
    for wc in np.arange(_TARGET_CROSSOVER, 3.9, -0.5):
        # the law is linear in P once I = P·wc/5: the P that crosses over at wc is 1/|C₁G| there
        (_, Dc), (Ny, _) = fam.paths([1.0, wc / 5.0, 0.0])
        z = np.exp(1j * wc * Ts)
        kp = 1.0 / abs(np.polyval(Ny, z) / np.polyval(Dc, z) * G(z))
        f = validate.loop_figures(G, fam, [kp, kp * wc / 5.0, 0.0])
        if f.stable and f.phase_margin >= _UNTUNED_PHASE_MARGIN and abs(f.crossover - wc) < 0.05 * wc:
            best = (float(kp), float(kp * wc / 5.0), 0.0)
            break
    p, i, d = best
    return round(p, 4), round(i, 4), d


PX4_EXPERIMENTS = ("inflight-torque", "inflight-rate-setpoint", "testbed-open-loop")


def fly_px4(
    aircraft: Aircraft,
    scenario: str,
    out_dir: str | os.PathLike,
    *,
    seed: int = 0,
    gyro_noise: float = 0.01,
    scale: float = 1.0,
) -> Path:
    """Fly ``scenario`` (one of :data:`PX4_EXPERIMENTS`) on ``aircraft`` by PX4's laws; the ULog's path.

    A test-bed scenario on an aircraft that cannot sit on one is refused (ValueError). The log's
    ``sys_uuid`` names the aircraft, so a fleet of zoo logs is a fleet of aircraft. ``scale``
    multiplies the excitation's amplitude (a weaker or a bolder experiment).
    """
    if scenario == "testbed-open-loop" and not aircraft.testbed:
        raise ValueError(f"{aircraft.name} does not sit on a test bed")
    sc = zoo_scenario(aircraft, scenario, scale)
    logs = write_scenario(
        sc,
        out_dir,
        seed=seed,
        plant=aircraft.plant(),
        parameters=aircraft.px4_parameters(),
        gyro_noise=gyro_noise,
        sys_uuid=_board_id(aircraft, seed),
        lead=0.0 if scenario == "testbed-open-loop" else 2.0,
    )
    return logs.ulog


ARDUPILOT_EXPERIMENTS = ("systemid-mixer", "systemid-rate")


def fly_ardupilot(
    aircraft: Aircraft,
    scenario: str,
    out_dir: str | os.PathLike,
    *,
    seed: int = 0,
    gyro_noise: float = 0.01,
    scale: float = 1.0,
) -> Path:
    """Fly an ArduCopter SYSTEMID ``scenario`` (one of :data:`ARDUPILOT_EXPERIMENTS`) on ``aircraft``; the .bin.

    The chirp's magnitude is the scenario's times ``scale``; at the mixer it is sized to the
    aircraft's authority as the torque PRBS is (:meth:`Aircraft.torque_amplitude`, ×1.7 for a chirp's
    crest factor). The board id names the aircraft.
    """
    sc = SYSTEMID_SCENARIOS[scenario]
    magnitude = 1.7 * aircraft.torque_amplitude() if sc.sid_axis == 11 else sc.magnitude
    log, _ = write_systemid_log(
        scenario,
        out_dir,
        seed=seed,
        parameters={**aircraft.ardupilot_parameters(), "SID_MAGNITUDE": scale * magnitude},
        gyro_noise=gyro_noise,
        board_id=_board_id(aircraft, seed),
        plant=aircraft.plant(),
    )
    return log


def _board_id(aircraft: Aircraft, seed: int) -> str:
    """24 hex digits, the aircraft's name hashed then the seed: PX4's sys_uuid, ArduPilot's board UID."""
    return f"{zlib.crc32(aircraft.name.encode()):08x}{seed:016x}"


def zoo_scenario(aircraft: Aircraft, scenario: str, scale: float = 1.0) -> Scenario:
    """``scenario`` sized for ``aircraft`` (a torque PRBS to its authority), its amplitude times ``scale``."""
    sc = SCENARIOS[scenario]
    if not sc.controllers:  # the thesis's test-bed level, scaled to keep the angle's wander as on plant (6.5)
        amplitude = sc.amplitude * _THESIS_DC_GAIN / _dc_gain(aircraft)
    elif sc.excitation_at == "torque":
        amplitude = aircraft.torque_amplitude()
    else:
        amplitude = sc.amplitude
    return replace(sc, amplitude=scale * amplitude)


AIRCRAFT: dict[str, Aircraft] = {
    a.name: a
    for a in (
        Aircraft("whoop-3in", "3-inch ducted cinewhoop, 250 g: quick motors, duct damping", 3.0, 0.25,
                 1100.0, 6.0, 0.010, 0.004),
        Aircraft("racer-5in", "5-inch racer, 650 g: nearly an integrator, 8 ms to the gyro", 5.0, 0.65,
                 1500.0, 0.8, 0.015, 0.008),
        Aircraft("ducted-4in", "4-inch shrouded quad, 500 g: strong aerodynamic damping", 4.0, 0.5,
                 600.0, 14.0, 0.020, 0.004, testbed=True),
        Aircraft("longrange-7in", "7-inch long-range quad, 900 g", 7.0, 0.9, 800.0, 1.2, 0.025, 0.008),
        Aircraft("quad-450", "450 mm quad on 10-inch props, 1.5 kg", 10.0, 1.5, 250.0, 2.0, 0.035, 0.008),
        Aircraft("coax-x8-13in", "X8 coaxial lifter on 13-inch props, 6 kg: a lightly damped arm mode at 55 rad/s",
                 13.0, 6.0, 110.0, 1.0, 0.050, 0.008, frame_mode=(55.0, 0.03)),
        Aircraft("hexa-12in", "hexacopter on 12-inch props, 5 kg: slow motors, 16 ms delay", 12.0, 5.0, 90.0, 3.0,
                 0.080, 0.016),
        Aircraft("camera-15in", "heavy camera quad on 15-inch props, 10 kg: almost no damping", 15.0, 10.0, 60.0,
                 0.3, 0.070, 0.012),
        Aircraft("thesis-ant1", "the thesis's ANT-1, its identified plant (6.5), on the test bed or in flight", 9.0,
                 1.4, 0.0, 0.0, 0.0, 0.020, testbed=True, identified=px4.thesis_pitch_plant(_TS)),
    )
}  # fmt: skip
