"""The tuned rate loop against the one that flies, on the data's plant model: is the new one no worse?

A certificate says a gain set is stable on the plant; it does not say the gain set is better than
what the aircraft already flies. The scorecard measures both loops on one plant model (the one the
certificate used): crossover, phase and gain margins, the closed loop's unit step (rise 10–90 %,
overshoot, time to within 5 %) and a unit torque-disturbance step (the rate's peak excursion and
the time until it stays within 5 % of that peak). :func:`judge` applies the rule a run is
``recommended`` by:

* the tuned loop keeps a ``MIN_PHASE_MARGIN`` = 40° phase margin and ``MIN_GAIN_MARGIN`` = 6 dB, and
* it crosses over at no less than ``MIN_CROSSOVER_RATIO`` = 0.9 × the flown loop's, unless the
  flown loop is itself short of margin (below ``POOR_PHASE_MARGIN`` = 30° or ``POOR_GAIN_MARGIN``
  = 6 dB): then more margin is the improvement, and the verdict says so — down to
  ``RESTORED_CROSSOVER_RATIO`` = 0.5 × the flown crossover, not at any price in speed.

Examples
--------
>>> import control
>>> from tuning import controllers, scorecard
>>> G = control.tf([0.5], [1, -0.9], 0.01)
>>> fam = controllers.proportional()
>>> fast, slow = scorecard.score(G, fam, [1.0]), scorecard.score(G, fam, [0.4])
>>> round(fast.crossover, 1), round(slow.crossover, 1)
(52.2, 18.3)
>>> scorecard.judge(slow, fast).better, scorecard.judge(fast, slow).better
(False, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import control
import numpy as np

from ._lti import as_state_space, family_closed_loop, freqresp, state_space_freqresp
from .controllers import ControllerFamily
from .validate import loop_figures

__all__ = [
    "FIGURES",
    "MIN_CROSSOVER_RATIO",
    "MIN_GAIN_MARGIN",
    "MIN_PHASE_MARGIN",
    "POOR_GAIN_MARGIN",
    "POOR_PHASE_MARGIN",
    "RESTORED_CROSSOVER_RATIO",
    "Judgement",
    "LoopScore",
    "judge",
    "score",
]

MIN_CROSSOVER_RATIO = 0.9
MIN_PHASE_MARGIN = 40.0  # degrees
MIN_GAIN_MARGIN = 6.0  # dB
POOR_PHASE_MARGIN = 30.0  # degrees
POOR_GAIN_MARGIN = 6.0  # dB
RESTORED_CROSSOVER_RATIO = 0.5
# (field, label, unit): what a scorecard shows, in this order
FIGURES = (
    ("crossover", "crossover", "rad/s"),
    ("phase_margin", "phase margin", "°"),
    ("gain_margin", "gain margin", "dB"),
    ("rise_time", "rise 10–90 %", "s"),
    ("overshoot", "overshoot", "%"),
    ("settling_time", "within 5 %", "s"),
    ("disturbance_peak", "torque-step peak", "rad/s"),
    ("disturbance_recovery", "torque-step recovery", "s"),
)
_DISTURBANCE_HORIZON = 5.0  # seconds: past it, a disturbance "never" recovers (inf)


@dataclass(frozen=True)
class LoopScore:
    """One rate loop's figures on a plant model (times in seconds, margins in degrees and dB).

    Attributes
    ----------
    crossover : float
        Highest frequency [rad/s] where |C_y·G| falls through 1 (0 without one).
    phase_margin, gain_margin : float
        180° + ∠C_y·G at the crossover; −20·log₁₀|C_y·G| at the phase crossovers where the loop
        gain is below 1, the least (inf when there is none): how much more gain the loop takes.
    stable : bool
    rise_time, overshoot, settling_time : float
        The closed loop's unit step: 10–90 % rise, overshoot [%], last entry into ±5 %.
    disturbance_peak, disturbance_recovery : float
        A unit torque step at the plant input: the rate's peak excursion [rad/s per unit torque]
        and the time it takes to stay within 5 % of that peak (inf past 5 s).
    """

    crossover: float
    phase_margin: float
    gain_margin: float
    stable: bool
    rise_time: float
    overshoot: float
    settling_time: float
    disturbance_peak: float
    disturbance_recovery: float

    def document(self) -> dict:
        """The figures as a JSON-ready dict (non-finite values as None)."""
        return {k: (bool(v) if k == "stable" else _finite(v)) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class Judgement:
    """What :func:`judge` decided: ``better`` (no worse than the flown loop), one sentence why, and the cause.

    ``cause`` is one of "as fast" (with the margins), "restores margin" (the flown loop is short of
    it), "slower", "short of margin" (the tuned loop's) or "unstable" (the tuned loop, on the model).
    """

    better: bool
    reason: str
    cause: str


def score(model, family: ControllerFamily, theta: Sequence[float], horizon: float | None = None) -> LoopScore:
    """The rate loop ``family(θ)`` closes on ``model``: margins, a reference step and a disturbance step.

    Parameters
    ----------
    model : control.TransferFunction or control.StateSpace
        The discrete plant model u → y.
    family, theta : ControllerFamily, array_like
        The controller; the step goes through its reference path, the margins through C_y only.
    horizon : float, optional
        Seconds simulated for the reference step (default: 10 / crossover, within 3–5 s: the PI
        zero's slow creep decides the time to within 5 %).

    Returns
    -------
    LoopScore

    Examples
    --------
    >>> import control
    >>> from tuning import controllers, scorecard
    >>> s = scorecard.score(control.tf([0.5], [1, -0.9], 0.01), controllers.proportional(), [1.0])
    >>> round(s.phase_margin, 1), s.gain_margin > 6, s.overshoot < 1
    (86.2, True, True)
    """
    G = as_state_space(model, "model")
    Ts = float(model.dt)
    (_, Dc), (Ny, _) = family.paths(theta)
    figures = loop_figures(model, family, theta)  # crossover, phase margin, stability: validate's
    w_c, pm, stable = figures.crossover, figures.phase_margin, figures.stable
    w = (np.arange(8192) + 0.5) * np.pi / (8192 * Ts)  # loop_figures' grid
    loop = freqresp((Ny, Dc), w, Ts) * state_space_freqresp(G, w, Ts)
    gm = _gain_margin(loop)
    nan = float("nan")
    if not stable:
        return LoopScore(w_c, pm, gm, False, nan, nan, nan, nan, nan)
    t_end = horizon if horizon is not None else float(np.clip(10.0 / max(w_c, 1e-3), 3.0, 5.0))
    t = np.arange(0.0, t_end + 0.5 * Ts, Ts)
    # in state space throughout: a polynomial product of an identified model's slow modes is ill-conditioned
    reference = control.ss(*family_closed_loop(G, family.paths(theta)), Ts)
    disturbance = control.feedback(control.ss(*G, Ts), control.ss(*as_state_space((Ny, Dc), "C_y"), Ts))
    y = np.squeeze(control.forced_response(reference, T=t, U=np.ones_like(t)).outputs)
    # the integrator takes the disturbance out over seconds, whatever the crossover
    t_d = np.arange(0.0, _DISTURBANCE_HORIZON + 0.5 * Ts, Ts)
    d = np.squeeze(control.forced_response(disturbance, T=t_d, U=np.ones_like(t_d)).outputs)
    rise, overshoot, settle = _step_figures(t, y, float(np.real(control.dcgain(reference))))
    peak = float(np.max(np.abs(d)))
    outside = np.nonzero(np.abs(d) > 0.05 * peak)[0]
    recovery = float(t_d[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t_d.size else float("inf")
    return LoopScore(w_c, pm, gm, True, rise, overshoot, settle, peak, recovery)


def judge(tuned: LoopScore, flown: LoopScore) -> Judgement:
    """Whether ``tuned`` is no worse than ``flown`` (module docstring: the rule), and why in one sentence.

    Examples
    --------
    >>> from tuning.scorecard import LoopScore, judge
    >>> flown = LoopScore(42.0, 34.0, 2.8, True, 0.03, 40.0, 0.3, 0.02, 0.5)
    >>> tuned = LoopScore(26.0, 48.0, 7.2, True, 0.05, 10.0, 0.2, 0.03, 0.6)
    >>> j = judge(tuned, flown)
    >>> j.better, j.reason.split(":")[0]
    (True, 'the flown loop is short of margin (34° phase, 2.8 dB gain)')
    """
    figures = (
        f"tuned {tuned.crossover:.3g} rad/s, {tuned.phase_margin:.0f}°, {tuned.gain_margin:.1f} dB; flown "
        f"{flown.crossover:.3g} rad/s, {flown.phase_margin:.0f}°, {flown.gain_margin:.1f} dB"
    )
    if not tuned.stable:
        return Judgement(False, f"the tuned loop is unstable on the data's model ({figures})", "unstable")
    short = []
    if not tuned.phase_margin >= MIN_PHASE_MARGIN:
        short.append(f"{tuned.phase_margin:.0f}° phase margin (needs {MIN_PHASE_MARGIN:.0f}°)")
    if not tuned.gain_margin >= MIN_GAIN_MARGIN:
        short.append(f"{tuned.gain_margin:.1f} dB gain margin (needs {MIN_GAIN_MARGIN:.0f} dB)")
    if short:
        reason = f"the tuned loop has only {' and '.join(short)} on the data's model ({figures})"
        return Judgement(False, reason, "short of margin")
    ratio = tuned.crossover / flown.crossover if flown.crossover > 0 else float("inf")
    flown_poor = flown.stable and not (
        flown.phase_margin >= POOR_PHASE_MARGIN and flown.gain_margin >= POOR_GAIN_MARGIN
    )
    if (not flown.stable or flown_poor) and ratio >= RESTORED_CROSSOVER_RATIO:
        what = (
            "unstable on the data's model"
            if not flown.stable
            else (f"short of margin ({flown.phase_margin:.0f}° phase, {flown.gain_margin:.1f} dB gain)")
        )
        return Judgement(
            True,
            f"the flown loop is {what}: the tuned one restores the margins, the improvement ({figures})",
            "restores margin",
        )
    needed = RESTORED_CROSSOVER_RATIO if flown_poor else MIN_CROSSOVER_RATIO
    if ratio < needed:
        return Judgement(
            False,
            f"the tuned loop crosses over at {ratio:.2f} × the flown one's (needs {needed:g} ×): "
            f"the aircraft would be slower ({figures})",
            "slower",
        )
    return Judgement(
        True, f"the tuned loop is as fast as the flown one or faster, with the margins ({figures})", "as fast"
    )


def _gain_margin(loop: np.ndarray) -> float:
    """−20·log₁₀|L| at the phase crossovers (∠L = −180° mod 360°) where |L| < 1: the least.

    Only the gain-increase margin: a crossing where |L| > 1 (an integrator's −180° at low frequency
    on a near-integrating plant) bounds how far the gain may fall, which no tuning here risks.
    """
    phase = np.unwrap(np.angle(loop))
    turns = np.floor((phase + np.pi) / (2 * np.pi))  # which −180° − 360°·k band the phase is in
    crossings = np.nonzero(np.diff(turns) != 0)[0]
    magnitudes = np.abs(loop[crossings])
    above = magnitudes[magnitudes < 1.0]
    if not above.size:
        return float("inf")
    return float(np.min(-20.0 * np.log10(above)))


def _step_figures(t: np.ndarray, y: np.ndarray, final: float) -> tuple[float, float, float]:
    """Rise 10–90 %, overshoot [%] and last entry into ±5 %, against the loop's DC gain ``final``
    (an integrator's slow creep has not settled within a few crossover periods)."""
    if not abs(final) > 1e-9:
        return float("nan"), float("nan"), float("nan")
    r = y / final

    def first(level: float) -> float:
        reached = np.nonzero(r >= level)[0]
        return float(t[reached[0]]) if reached.size else float("inf")

    overshoot = float(max(0.0, (np.max(r) - 1.0) * 100.0))
    outside = np.nonzero(np.abs(r - 1.0) > 0.05)[0]
    if not outside.size:
        settle = float(t[0])
    else:
        settle = float(t[outside[-1] + 1]) if outside[-1] + 1 < t.size else float("inf")
    return first(0.9) - first(0.1), overshoot, settle


def _finite(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None
