"""How good a tuned pitch cascade is on the true plant, against the class optimum of the family it flies.

A tuning is judged where a user's aircraft would judge it: on the plant that flew, not on the
model the data gave. For the reference models the run chose (its ``reference_models`` artefact),
the class optimum is the least model-matching cost J_MR = mean |T − M|² that the rate law as
flown reaches on the true plant (P > 0, I ≥ 0, D ≥ 0): PX4's with D on the derivative low-passed
at 30 Hz (``IMU_DGYRO_CUTOFF``), or ArduCopter's AC_PID with its 20 Hz target and D filters —
Nelder–Mead from the tuned gains and from the flown ones. The outer loop is
judged against the best attitude P for the tuned rate gains, with the thesis's outer weight (a
9th-order Butterworth at 200 rad/s).

Examples
--------
>>> from simulate import judge, zoo
>>> a = zoo.AIRCRAFT["quad-450"]
>>> run = {"reference_models": {"inner": {"wn": 30.0, "zeta": 0.5, "delay_s": 0.012},
...                             "outer": {"wn": 15.0, "zeta": 0.7, "delay_s": 0.012}}}
>>> gains = {**{k: v for k, v in a.px4_parameters().items()}, "MC_PITCHRATE_K": 1.0}
>>> j = judge.judge_px4(a.plant(), run, gains)
>>> j.stable, j.inner_ratio >= 1.0
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy import optimize

from tuning import controllers, px4, reference, scorecard, validate
from tuning.cascade_policy import reference_from_document

__all__ = ["Judged", "judge", "judge_px4", "model_error"]

_TS = 0.004


@dataclass(frozen=True)
class Judged:
    """A tuned cascade on the true plant.

    Attributes
    ----------
    stable : bool
        Whether the tuned cascade is stable on the true plant.
    inner_ratio : float
        J_MR of the tuned rate loop ÷ the class optimum's, for the run's M_i (inf when unstable).
    outer_ratio : float
        J_MR of the tuned cascade ÷ the best for its rate gains (the attitude P alone optimised).
    tuned, flown : tuning.scorecard.LoopScore
        Both rate loops scored on the true plant.
    """

    stable: bool
    inner_ratio: float
    outer_ratio: float
    tuned: scorecard.LoopScore
    flown: scorecard.LoopScore


def _costs(plant, family, theta, kp_o: float, Mi, Mo, Wo) -> tuple[float, float]:
    Ti, To = validate.cascade_closed_loop(plant, px4.integrator(_TS), family, theta, controllers.proportional(), [kp_o])
    if not validate.is_stable(Ti):
        return np.inf, np.inf
    jo = validate.model_matching_cost(To, Mo, Wo) if validate.is_stable(To) else np.inf
    return validate.model_matching_cost(Ti, Mi), jo


# autopilot: (the rate law as flown, its rate gains' names, its attitude P's name)
_LAWS = {
    "px4": (lambda: controllers.px4_rate(_TS, d_filter=30.0), "MC_PITCHRATE_", "MC_PITCH_P"),
    "ardupilot": (lambda: controllers.ac_pid(_TS, 20.0, 0.0, 20.0), "ATC_RAT_PIT_", "ATC_ANG_PIT_P"),
}


def judge_px4(plant: control.TransferFunction, run: dict, gains: dict, flown: dict | None = None) -> Judged:
    """:func:`judge` for a PX4 run."""
    return judge(plant, run, gains, flown, "px4")


def judge(
    plant: control.TransferFunction, run: dict, gains: dict, flown: dict | None = None, autopilot: str = "px4"
) -> Judged:
    """Judge a run's pitch gains on ``plant``: the run's artefacts (reference models) and its gains.

    ``flown`` is the parameter set in force (its rate gains), scored beside the tuned one; default
    the tuned gains themselves. ``autopilot`` "px4" or "ardupilot" names the law and parameters.
    """
    make_family, prefix, attitude = _LAWS[autopilot]
    family = make_family()
    models = run["reference_models"]
    Mi = reference_from_document(models["inner"], _TS)
    Mo = reference_from_document(models["outer"], _TS)
    Wo = reference.butterworth(9, 200.0, _TS)
    k = float(gains.get(f"{prefix}K", 1.0))  # PX4's MC_PITCHRATE_K scales all three
    theta = [k * gains[f"{prefix}{n}"] for n in "PID"]
    theta_flown = theta if flown is None else [flown[f"{prefix}{n}"] for n in "PID"]
    tuned_score = scorecard.score(plant, family, theta)
    flown_score = scorecard.score(plant, family, theta_flown)
    ji, jo = _costs(plant, family, theta, gains[attitude], Mi, Mo, Wo)
    if not np.isfinite(ji) or not np.isfinite(jo):
        return Judged(False, np.inf, np.inf, tuned_score, flown_score)
    best = ji
    for start in (theta, theta_flown, [theta[0], 0.5 * theta[1], theta[2] + 0.3 * theta[0] / 50.0]):
        scale = np.maximum(np.abs(np.asarray(start, float)), [1e-4, 1e-3, 1e-5])

        def f(x, scale=scale):
            th = x * scale
            return np.inf if th[0] <= 0 or th[1] < 0 or th[2] < 0 else _costs(plant, family, th, 1.0, Mi, Mo, Wo)[0]

        res = optimize.minimize(f, np.ones(3), method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-14})
        best = min(best, float(res.fun))
    outer = optimize.minimize_scalar(
        lambda kp: _costs(plant, family, theta, kp, Mi, Mo, Wo)[1], bounds=(0.3, 40.0), method="bounded"
    )
    return Judged(True, ji / best, jo / min(float(outer.fun), jo), tuned_score, flown_score)


def model_error(model, plant: control.TransferFunction, w_lo: float, w_hi: float) -> tuple[float, float]:
    """(max relative magnitude error, max phase error [degrees]) of ``model`` against ``plant`` on [w_lo, w_hi].

    Examples
    --------
    >>> import control
    >>> from simulate.judge import model_error
    >>> G = control.tf([0.1], [1, -0.9], 0.004)
    >>> [round(e, 6) for e in model_error(G, G, 1.0, 100.0)]
    [0.0, 0.0]
    """
    Ts = float(plant.dt)
    w = np.geomspace(max(w_lo, 1e-3), min(w_hi, 0.99 * np.pi / Ts), 200)
    z = np.exp(1j * w * Ts)
    m, g = np.squeeze(model(z)), np.squeeze(plant(z))
    ratio = m / g
    return float(np.max(np.abs(np.abs(ratio) - 1.0))), float(np.max(np.abs(np.degrees(np.angle(ratio)))))
