"""ArduCopter's cascades tuned from its SYSTEMID flights: what ArduPilot brings to the one cascade policy.

The policy — instrument per kind, reference models and the bandwidth search, refinement, the
certificate gate and the status — is :mod:`tuning.cascade_policy`'s, the same as PX4's. This
module is ArduPilot's side of it (:data:`ARDUPILOT_LAW`) and its entry point :func:`tune`:

* **The law.** AC_PID on the rate (:func:`tuning.controllers.ac_pid`: target filtered at
  ``FLTT``, error at ``FLTE``, D on the error's derivative filtered at ``FLTD``, I on the current
  error), the square-root angle controller's linear region as the outer P (``ATC_ANG_*_P``).
  The filters are the log's: they are part of the law, not tuned. ``feedforward`` tunes ``FF``.
* **The excitation.** ``closed-loop-input`` (``SID_AXIS`` 10–12, the chirp added at the mixer):
  ū is the logged injection ``SIDD.Targ`` itself (role ``input_excitation``), nothing to reconstruct.
  ``closed-loop-reference`` (7–9, at the rate target): ``SIDD.Targ`` in rad/s; (1, 2, 4, 5, at the
  attitude target): P·``SIDD.Targ`` at the rate setpoint, plus what the rate target carries beyond
  the P law (r − P·(θ_sp − θ), the target's feed-forward).
* **Units and ranges.** ``ATC_RAT_*`` in ArduPilot's s/rad (rad/s in, normalised output out, no
  K multiplier), ``ATC_ANG_*_P`` in 1/s; ArduPilot's documented ``@Range``
  (:func:`tuning.ardupilot.violations`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .cascade_policy import (
    CascadeOptions,
    CascadeTuning,
    MissingSignalsError,
    recovered_reference_excitation,
    tune_with,
)
from .cascade_policy import predict_flown as _predict_flown
from .exceptions import TuningInputError
from .loops import LoopPair

__all__ = ["ARDUPILOT_LAW", "predict_flown", "tune"]


class _ArduPilotLaw:
    """ArduPilot's side of the policy: AC_PID with the log's filters, C_d from ``ATC_*``, its names and ranges."""

    name = "ArduPilot"
    closed_loop_identification = "sweep"

    def inner_family(self, pair: LoopPair, params: dict[str, float], Ts: float, options: CascadeOptions):
        from . import ardupilot

        if pair.family != "attitude":
            raise TuningInputError(f"{pair.name}: ArduPilot's position loops are not tuned yet (attitude pairs only)")
        loop = ardupilot.loop_sample_time(params)
        if abs(Ts - loop) > 0.05 * loop:
            # AC_PID's filters and its D are the loop's: a record on another grid is another law
            raise TuningInputError(
                f"the record's sample time {1e3 * Ts:.2f} ms is not the main loop's {1e3 * loop:.2f} ms "
                f"(SCHED_LOOP_RATE {1 / loop:g} Hz): log RATE and ATT every loop (LOG_BITMASK with ATTITUDE_FAST)"
            )
        return ardupilot.rate_family(pair.axis, params, Ts, feedforward=options.feedforward)

    def flown(self, pair: LoopPair, params: dict[str, float], Ts: float, version: str):
        from . import ardupilot

        family = ardupilot.rate_family(pair.axis, params, Ts)
        return family, ardupilot.RateGains.from_parameters(pair.axis, params).theta(family.names)

    def attitude_gain(self, params: dict[str, float], axis: str) -> float:
        from . import ardupilot

        return ardupilot.attitude_gain(params, axis)

    def input_excitation(self, signals, pair: LoopPair, params, Ts: float) -> np.ndarray:
        if "input_excitation" not in signals:
            raise MissingSignalsError(
                "a mixer experiment's ū is the logged SYSTEMID injection (SIDD.Targ), which the record lacks",
                ("input_excitation",),
            )
        return signals["input_excitation"]

    def reference_excitation(self, signals, attitude_p: float) -> np.ndarray:
        """SIDD.Targ on the rate target; for a chirp on the attitude target, P·Targ plus whatever else the
        rate target carries beyond the P law (r − P·(θ_sp − θ): the target's feed-forward)."""
        if "attitude_excitation" not in signals:
            return recovered_reference_excitation(signals, attitude_p)
        chirp = attitude_p * signals["attitude_excitation"]
        if "r_inner" in signals and "r_outer" in signals:
            return recovered_reference_excitation(signals, attitude_p) + chirp
        return chirp

    def parameters(self, result, pair: LoopPair, params: dict[str, float], version: str):
        from . import ardupilot

        inner = ardupilot.parameters(pair.inner, {k: v for k, v in result.inner.gains.items() if k != "kff" or v})
        outer = ardupilot.parameters(pair.outer, {"kp": result.outer.gains["kp"]})
        return {**inner, **outer}, {**dict.fromkeys(inner, pair.inner), **dict.fromkeys(outer, pair.outer)}

    def violations(self, gains, version: str) -> list:
        from . import ardupilot

        return ardupilot.violations(gains)


ARDUPILOT_LAW = _ArduPilotLaw()


def tune(
    loop: str,
    kind: str,
    signals: Mapping[str, np.ndarray],
    Ts: float,
    parameters: Mapping[str, float],
    version: str | None = None,
    options: CascadeOptions | None = None,
) -> CascadeTuning:
    """Tune an ArduCopter attitude pair from one SYSTEMID experiment's record.

    Parameters
    ----------
    loop : str
        ``"roll-attitude"``, ``"pitch-attitude"`` or ``"yaw-attitude"``.
    kind : {"closed-loop-input", "closed-loop-reference", "open-loop"}
        The experiment (:attr:`tuning.ardupilot.SidAxis.tuned_kind` of its ``SID_AXIS``).
    signals : mapping of str to ndarray
        The record on one grid: ``u`` (``RATE.*Out``), ``y_inner`` (rate, rad/s), ``y_outer``
        (angle, rad) and, as the kind needs them, ``input_excitation`` (``SIDD.Targ`` at the mixer),
        ``excitation`` (``SIDD.Targ`` on the rate target, rad/s), ``r_inner``, ``r_outer``.
    Ts : float
        Sample time [s]: the main loop's (:func:`tuning.ardupilot.loop_sample_time`).
    parameters : mapping
        The ArduPilot parameters in force (``ATC_RAT_*``, ``ATC_ANG_*_P``).
    version : str, optional
        The firmware (for the record; ArduPilot's names and units have not changed).
    options : CascadeOptions, optional

    Returns
    -------
    CascadeTuning

    Examples
    --------
    A mixer chirp (``SID_AXIS`` 11) on plant (6.5) flown by AC_PID at 250 Hz, tuned automatically:

    >>> import numpy as np
    >>> from tuning import ardupilot, ardupilot_cascade, controllers, px4, simulation
    >>> Ts, rng = 0.004, np.random.default_rng(1)
    >>> params = {"ATC_RAT_PIT_P": 0.05, "ATC_RAT_PIT_I": 0.1, "ATC_RAT_PIT_D": 0.001, "ATC_ANG_PIT_P": 4.5,
    ...           "SCHED_LOOP_RATE": 250}
    >>> flown = (ardupilot.rate_family("pitch", params, Ts), [0.05, 0.1, 0.001])
    >>> t = np.arange(15000) * Ts
    >>> chirp = 0.05 * np.sin(2 * np.pi * 0.5 * t[-1] / np.log(40) * (np.exp(np.log(40) * t / t[-1]) - 1))
    >>> G = px4.thesis_pitch_plant(Ts)
    >>> noise = 0.002 * rng.standard_normal(t.size)  # the gyro's, fed back by C_d
    >>> exp = simulation.closed_loop_experiment(G, flown, chirp, outer_plant=px4.integrator(Ts) * G,
    ...     outer=(controllers.proportional(), [4.5]), outer_input="u", noise_inner=noise)
    >>> signals = {"u": exp.u, "y_inner": exp.y_inner, "y_outer": exp.y_outer, "input_excitation": chirp}
    >>> run = ardupilot_cascade.tune("pitch-attitude", "closed-loop-input", signals, Ts, params)
    >>> run.status, round(run.gains["ATC_RAT_PIT_P"], 3), round(run.gains["ATC_ANG_PIT_P"], 1)
    ('recommended', 0.036, 7.9)
    """
    return tune_with(ARDUPILOT_LAW, loop, kind, signals, Ts, parameters, version or "", options)


def predict_flown(loop: str, parameters: Mapping[str, float], plant: dict, version: str | None = None):
    """The gains in force predicted on another run's plant model (:func:`tuning.cascade_policy.predict_flown`).

    The attitude loop's prediction is None where the log's attitude controller feeds its target's
    rate forward (:func:`tuning.ardupilot.rate_feedforward`): the P law alone is not what it flew.
    """
    from . import ardupilot

    predicted = _predict_flown(ARDUPILOT_LAW, loop, parameters, plant, version or "")
    if predicted is not None and ardupilot.rate_feedforward(parameters):
        predicted["outer"] = None
    return predicted
