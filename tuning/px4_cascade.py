"""PX4's cascades tuned from one experiment: the instrument, C_d, the reference models, the gate and the units.

The policy — instrument per kind, reference models and the bandwidth search, refinement, the
certificate gate and the status — is :mod:`tuning.cascade_policy`'s, written once for every
autopilot. This module is what PX4 brings to it (:data:`PX4_LAW`) and PX4's entry point :func:`tune`:

* **The law.** PX4's rate law with its D term on the ``IMU_DGYRO_CUTOFF``-filtered derivative of
  the measurement (:func:`tuning.px4.d_term_cutoff`) and, for yaw, its torque low-passed at
  ``MC_YAW_TQ_CUTOFF`` (:func:`tuning.px4.output_cutoff`), or for a position pair the thesis's velocity
  PID; C_d from the log's ``MC_*`` gains.
* **The excitation.** ``closed-loop-input``: ū = τ − C_d(r, ω, ω̇) replayed with the gains in
  force (:func:`input_excitation`). ``closed-loop-reference``: the autotuner's logged rate_sp,
  else r − K_P·(θ_sp − θ) (:func:`reference_excitation`).
* **Units and ranges.** Gains as PX4 parameters of the log's firmware (:func:`tuning.px4.parameters`):
  rate gains divided by the log's ``MC_*RATE_K``, velocity gains in PX4's m/s² per m/s (or thrust
  units before v1.11, by ``MPC_THR_HOVER``); PX4's documented ranges (:mod:`tuning.px4_ranges`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .cascade_policy import (
    AUTO_BOUNDS,
    AUTO_FRACTION,
    AUTO_OUTER_RATIO,
    CascadeOptions,
    CascadeTuning,
    LoopReference,
    MissingSignalsError,
    model_from_document,
    recovered_reference_excitation,
    reference_from_document,
    tune_with,
)
from .cascade_policy import predict_flown as _predict_flown
from .exceptions import TuningInputError
from .loops import LoopPair

__all__ = [
    "AUTO_BOUNDS",
    "AUTO_FRACTION",
    "AUTO_OUTER_RATIO",
    "PX4_LAW",
    "CascadeOptions",
    "CascadeTuning",
    "LoopReference",
    "MissingSignalsError",
    "input_excitation",
    "model_from_document",
    "predict_flown",
    "reference_excitation",
    "reference_from_document",
    "tune",
]


def input_excitation(
    signals: Mapping[str, np.ndarray], axis: str, parameters: Mapping[str, float], Ts: float
) -> np.ndarray:
    """ū = τ − C_d(r, ω, ω̇): PX4's rate law replayed with the gains in force.

    (:func:`tuning.px4.reconstruct_excitation`, the integral's start making ū zero-mean.)

    Needs the roles ``u``, ``r_inner``, ``y_inner`` and ``y_inner_dot``; a missing one raises
    :class:`MissingSignalsError`.
    """
    from . import px4

    missing = tuple(r for r in ("r_inner", "y_inner_dot") if r not in signals)
    if missing:
        what = " and ".join({"r_inner": "rate setpoint", "y_inner_dot": "rate derivative"}[r] for r in missing)
        raise MissingSignalsError(
            f"reconstructing the excitation ū = τ − C_d(r, ω, ω̇) needs the logged {what}", missing
        )
    s = signals
    gains = px4.RateGains.from_parameters(axis, parameters)
    return px4.reconstruct_excitation(
        s["u"], s["r_inner"], s["y_inner"], s["y_inner_dot"], gains, Ts, integral0="zero-mean"
    )


def reference_excitation(signals: Mapping[str, np.ndarray], attitude_p: float) -> np.ndarray:
    """The rate-setpoint excitation: PX4's autotuner's logged rate_sp, else r − K_P·(θ_sp − θ)."""
    return recovered_reference_excitation(signals, attitude_p)


class _PX4Law:
    """PX4's side of the policy: its rate law with the D-term filter, C_d from ``MC_*``, its names and ranges."""

    name = "PX4"
    closed_loop_identification = "pbsid"

    def inner_family(self, pair: LoopPair, params: dict[str, float], Ts: float, options: CascadeOptions):
        from . import controllers, px4

        if pair.family == "position":
            return controllers.px4_rate(Ts)
        return controllers.px4_rate(
            Ts,
            feedforward=options.feedforward,
            d_filter=px4.d_term_cutoff(params, Ts),
            output_filter=px4.output_cutoff(params, pair.axis, Ts),
        )

    def flown(self, pair: LoopPair, params: dict[str, float], Ts: float, version: str):
        from . import controllers, px4

        flown = px4.gains_from_parameters(pair.inner, params, version=version)
        missing = {"kp", "ki", "kd"} - set(flown)
        if missing:
            raise TuningInputError(f"the log lacks the rate gains in force ({sorted(missing)}) that C_d needs")
        output_filter = px4.output_cutoff(params, pair.axis, Ts) if pair.family == "attitude" else None
        family = controllers.px4_rate(Ts, d_filter=px4.d_term_cutoff(params, Ts), output_filter=output_filter)
        return family, [flown["kp"], flown["ki"], flown["kd"]]

    def attitude_gain(self, params: dict[str, float], axis: str) -> float:
        from . import px4

        return px4.attitude_gain(params, axis)

    def input_excitation(self, signals, pair: LoopPair, params, Ts: float) -> np.ndarray:
        return input_excitation(signals, pair.axis, params, Ts)

    def reference_excitation(self, signals, attitude_p: float) -> np.ndarray:
        return reference_excitation(signals, attitude_p)

    def parameters(self, result, pair: LoopPair, params: dict[str, float], version: str):
        """Rate gains divided by the log's ``MC_*RATE_K``; velocity gains in PX4's m/s² per m/s (or thrust
        units before v1.11, by ``MPC_THR_HOVER``)."""
        from . import px4

        inner_gains = {k: v for k, v in result.inner.gains.items() if k in ("kp", "ki", "kd", "kff")}
        if pair.family == "position":
            # x and y: the thesis's tilt units (pitch for x, roll for y: tilt_from_acceleration's a_y = +g·φ)
            units = "pitch" if pair.axis in ("x", "y") else "acceleration"
            gains = px4.parameters(
                pair.inner, inner_gains, version=version, units=units, hover_thrust=px4.hover_thrust(params)
            )
        else:
            rate_k = px4.RateGains.from_parameters(pair.axis, params).k
            gains = px4.parameters(pair.inner, inner_gains, version=version, rate_k=rate_k)
        loops = dict.fromkeys(gains, pair.inner)
        outer = px4.parameters(pair.outer, {"kp": result.outer.gains["kp"]}, version=version)
        gains.update(outer)
        loops.update(dict.fromkeys(outer, pair.outer))
        return gains, loops

    def violations(self, gains, version: str) -> list:
        from . import px4_ranges

        return px4_ranges.violations(gains, version)


PX4_LAW = _PX4Law()


def tune(
    loop: str,
    kind: str,
    signals: Mapping[str, np.ndarray],
    Ts: float,
    parameters: Mapping[str, float],
    version: str | None = None,
    options: CascadeOptions | None = None,
) -> CascadeTuning:
    """Tune a PX4 loop pair from one experiment's record; a tuning that raises is a "failed" result.

    Parameters
    ----------
    loop : str
        The loop pair (:data:`tuning.loops.LOOP_PAIRS`), e.g. ``"pitch-attitude"``.
    kind : {"open-loop", "closed-loop-input", "closed-loop-reference"}
        The experiment.
    signals : mapping of str to ndarray
        The record on one grid: ``u``, ``y_inner``, ``y_outer`` and, as the kind needs them,
        ``r_inner``, ``r_outer``, ``y_inner_dot``, ``excitation``.
    Ts : float
        Sample time [s].
    parameters : mapping
        The PX4 parameters in force (gains, ``IMU_DGYRO_CUTOFF``, ``MPC_THR_HOVER``…).
    version : str, optional
        The firmware, for the parameter names and ranges (default v1.14.0).
    options : CascadeOptions, optional
        References, weights, instrument, certificate and refinement settings.

    Returns
    -------
    CascadeTuning

    Examples
    --------
    A test-bed record of plant (6.5), the loops off, tuned with the thesis's models:

    >>> import control
    >>> import numpy as np
    >>> from tuning import px4, px4_cascade
    >>> Ts, rng = 0.004, np.random.default_rng(0)
    >>> G = px4.thesis_pitch_plant(Ts)
    >>> u = 0.05 * np.repeat(rng.choice([-1.0, 1.0], 5000), 3)
    >>> q = control.forced_response(G, U=u).outputs + 0.005 * rng.standard_normal(u.size)
    >>> theta = np.cumsum(q) * Ts
    >>> options = px4_cascade.CascadeOptions(inner=px4_cascade.LoopReference(56.0, 0.33, delay=0.02),
    ...     outer=px4_cascade.LoopReference(45.0, 0.52, delay=0.02, pole=45.0))
    >>> run = px4_cascade.tune("pitch-attitude", "open-loop", {"u": u, "y_inner": q, "y_outer": theta}, Ts,
    ...                        {"IMU_DGYRO_CUTOFF": 30.0}, options=options)
    >>> run.certificate["passed"], run.status, round(run.gains["MC_PITCHRATE_D"], 4)
    (True, 'out of range', 0.0015)
    """
    return tune_with(PX4_LAW, loop, kind, signals, Ts, parameters, version or "v1.14.0", options)


def predict_flown(loop: str, parameters: Mapping[str, float], plant: dict, version: str | None = None):
    """The gains in force predicted on another run's plant model (:func:`tuning.cascade_policy.predict_flown`)."""
    return _predict_flown(PX4_LAW, loop, parameters, plant, version or "v1.14.0")
