"""One experiment to a tuned cascade, for any autopilot: the instrument, C_d, references, the gate, the status.

The policy for a loop pair, written once (thesis chapter 6 and this project's decisions); what
differs between autopilots — the law the aircraft flies, C_d's gains, how the excitation is
recovered from a log, the parameter names and their documented ranges — comes from an
:class:`AutopilotLaw` (PX4's in :mod:`tuning.px4_cascade`, ArduPilot's in
:mod:`tuning.ardupilot_cascade`):

* **Families.** The inner loop is the law the aircraft flies (the autopilot's), or for a
  position pair the thesis's velocity PID; the outer loop a proportional gain.
* **Instrument per kind.** ``open-loop`` data: OE(5, 5) (Steiglitz–McBride; ARX is biased under
  output noise). ``closed-loop-input``: the closed-loop instrument with the excitation ū at the
  plant input, C_d being both loops as flown. ``closed-loop-reference``: the closed-loop
  instrument with the excitation at the rate setpoint. OE, ARX or none on closed-loop data are
  refused: the fed-back noise biases them.
* **Reference models.** Given, or automatic: second order with the plant's input delay (from the
  data), ζ = 0.5 (attitude) or 0.7 with a zero at 1.4·ω_n (velocity); ω_n is ``AUTO_FRACTION`` of
  the largest ω_n in ``AUTO_BOUNDS`` whose cascade passes both certificates
  (:func:`tuning.reference.search_bandwidth`; an ω_n whose gains exceed a documented maximum
  counts as too fast), the outer model at ``AUTO_OUTER_RATIO``·ω_n,i with ζ = 0.7. Where the
  tuned rate loop lacks 40° or 6 dB of margin on the data's model, ω_n,i steps down by 10 % until
  it has them (at most six steps, each still certified).
* **Refinement.** VRFT's gains of an attitude cascade are refined on the data's plant model
  (:func:`tuning.refine.model_matching`) unless ``refine`` is off.
* **Status.** ``recommended`` when both certificates pass, every gain lies inside the autopilot's
  documented range and the rate loop is no worse than the one flown on the data's model
  (:func:`tuning.scorecard.judge`: 40° and 6 dB of margin, a crossover at least 0.9 × the flown
  one's unless the flown loop is short of margin); else ``out of range``,
  ``keep current``, ``rejected`` (a certificate fails), ``uncertified`` (the data cannot
  decide), ``comparison only`` (a structure the autopilot cannot fly) or ``failed`` (tuning raised).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from .exceptions import NonMinimumPhaseError, NotIdentifiableError, TuningInputError
from .loops import LoopPair, loop_pair

__all__ = [
    "AUTO_BOUNDS",
    "AUTO_FRACTION",
    "AUTO_OUTER_RATIO",
    "AutopilotLaw",
    "CascadeOptions",
    "CascadeTuning",
    "LoopReference",
    "MissingSignalsError",
    "model_from_document",
    "predict_flown",
    "recovered_reference_excitation",
    "reference_from_document",
    "tune_with",
]

AUTO_FRACTION = 0.7  # of the certified bandwidth limit: margin for what one experiment cannot show
AUTO_OUTER_RATIO = 0.5
# position: thesis 6.3 flew 1.3 rad/s; models matched faster on a simple plant destabilised the real aircraft.
# Yaw is slower than roll and pitch on every multirotor (drag torque, not thrust; PX4 low-passes its torque
# at MC_YAW_TQ_CUTOFF, 2 Hz, and its autotuner designs yaw for a 0.2 s rise time against 0.14 s)
AUTO_BOUNDS = {"attitude": (10.0, 150.0), "yaw": (2.0, 60.0), "position": (0.5, 2.0)}
_SEARCH_RTOL = 0.05
_MARGIN_STEPS = 6  # 10 % each: down to 0.53 × the first pick for the margins
_COLLAPSED = 1e-6  # a rate gain at or below this has hit the refinement's bound at 0
# the velocity reference's zero, as a multiple of its ω_n (thesis 6.3)
_VELOCITY_ZERO_RATIO = 1.4


class MissingSignalsError(TuningInputError):
    """An experiment kind needs signals the record does not carry; ``signals`` names them (roles)."""

    def __init__(self, message: str, signals: tuple[str, ...]) -> None:
        super().__init__(message)
        self.signals = signals


@dataclass(frozen=True)
class LoopReference:
    """A second-order reference model: ω_n [rad/s] (None: searched), ζ, delay [s], pole and zero [rad/s].

    ``zero_ratio`` puts the zero at that multiple of ω_n (the automatic velocity model's 1.4);
    ``bounds`` limit the search of ω_n; ``delay`` None is the plant's input delay, from the data.
    """

    wn: float | None
    zeta: float
    delay: float | None = None
    pole: float | None = None
    zero: float | None = None
    zero_ratio: float | None = None
    bounds: tuple[float, float] | None = None

    def zero_at(self, wn: float) -> float | None:
        return self.zero if self.zero is not None else (None if self.zero_ratio is None else self.zero_ratio * wn)


@dataclass(frozen=True)
class CascadeOptions:
    """How to tune a loop pair (the spec file's ``[experiment.tuning]``, as the tuning sees it)."""

    method: str = "vrft"  # vrft | cbt
    structure: str = "px4"  # px4: the autopilot's own rate law | pid (the SISO PID: comparison only)
    feedforward: bool = False
    instrument: str | None = None  # none | arx | oe | closed-loop; None: oe open-loop, closed-loop otherwise
    oe: tuple[int, int] = (5, 5)
    arx: tuple[int, int] = (5, 5)
    certify: bool = True
    refine: bool = True
    inner: LoopReference | None = None  # None: the automatic model
    outer: LoopReference | None = None
    inner_weight: tuple[int, float] | None = None  # (Butterworth order, cutoff rad/s)
    outer_weight: tuple[int, float] | None = None
    on_search_step: Callable[[int, int, object], None] | None = field(default=None, compare=False)


@dataclass(frozen=True)
class CascadeTuning:
    """A tuned loop pair: its gains as the autopilot's parameters, status and reason, certificates and artefacts.

    ``gains`` maps parameter names to tuned values, ``previous`` to the values in force (None where the
    log lacks one), ``gain_loops`` each name to its loop; ``certificate`` summarises both loops'
    (status, passed, the smaller margin, the larger Δ); ``metrics`` are numbers for the store;
    ``artefacts`` a JSON document (certificates, reference models, instrument, plant model, search).
    """

    method: str
    status: str
    reason: str
    gains: dict[str, float] = field(default_factory=dict)
    previous: dict[str, float | None] = field(default_factory=dict)
    gain_loops: dict[str, str] = field(default_factory=dict)
    certificate: dict[str, object] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    metrics: dict[str, float] = field(default_factory=dict)
    artefacts: dict[str, object] = field(default_factory=dict)


# --------------------------------------------------------------------------- the autopilot
class AutopilotLaw(Protocol):
    """What the policy needs of an autopilot: its rate law, C_d, the excitation, its parameters and ranges."""

    name: str  # "PX4", "ArduPilot": in the reasons a run gives
    # how closed-loop data's plant model is identified: "pbsid" (broadband excitation: PRBS, steps)
    # or "sweep" (a chirp, fitted in the frequency domain: tuning.frf)
    closed_loop_identification: str

    def inner_family(self, pair: LoopPair, params: dict[str, float], Ts: float, options: CascadeOptions):
        """The inner loop's family to tune (the law the aircraft flies, with the log's filters)."""

    def flown(self, pair: LoopPair, params: dict[str, float], Ts: float, version: str) -> tuple[object, list[float]]:
        """C_d's inner loop as flown: (family, θ); TuningInputError when the log lacks a gain."""

    def attitude_gain(self, params: dict[str, float], axis: str) -> float:
        """The outer (attitude) P in force."""

    def input_excitation(self, signals: Mapping[str, np.ndarray], pair: LoopPair, params, Ts: float) -> np.ndarray:
        """ū at the plant input of a closed-loop-input experiment."""

    def reference_excitation(self, signals: Mapping[str, np.ndarray], attitude_p: float) -> np.ndarray:
        """The excitation at the rate setpoint of a closed-loop-reference experiment."""

    def parameters(
        self, result, pair: LoopPair, params: dict[str, float], version: str
    ) -> tuple[dict[str, float], dict[str, str]]:
        """The tuned cascade (a :class:`tuning.cascade.CascadeResult`) as parameters {name: value}, inner
        loop's first, and the loop each belongs to."""

    def violations(self, gains: Mapping[str, float], version: str) -> list:
        """The values outside their documented ranges (:class:`tuning.ranges.Violation`)."""


def recovered_reference_excitation(signals: Mapping[str, np.ndarray], attitude_p: float) -> np.ndarray:
    """The rate-setpoint excitation as logged (role ``excitation``), else r − K_P·(θ_sp − θ).

    Whatever the rate setpoint carries beyond the attitude P law is exogenous: an injected chirp,
    an autotuner's steps, the target's feed-forward.
    """
    s = signals
    if "excitation" in s:
        return s["excitation"]
    if "r_outer" not in s or "r_inner" not in s:
        raise MissingSignalsError(
            "no logged rate-setpoint excitation, and no rate and attitude setpoints to recover it",
            ("excitation", "r_outer"),
        )
    # the angle error wrapped to (−π, π]: a heading setpoint and estimate can sit either side of ±π
    error = np.angle(np.exp(1j * (np.asarray(s["r_outer"], float) - np.asarray(s["y_outer"], float))))
    return s["r_inner"] - attitude_p * error


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class _Plan:
    """What tuning a record takes: families, instrument, delay, reference settings and the autopilot's law."""

    law: AutopilotLaw
    pair: LoopPair
    inner: object
    outer: object
    instrument: object
    instrument_name: str
    options: CascadeOptions
    delay: int
    Ts: float
    version: str
    params: dict[str, float]

    @property
    def position(self) -> bool:
        return self.pair.family == "position"


def _plan(
    law: AutopilotLaw, pair: LoopPair, kind: str, signals, Ts: float, params: dict, version: str, o: CascadeOptions
) -> _Plan:
    from . import controllers, identify, vrft

    position = pair.family == "position"
    if position and kind != "open-loop":
        raise TuningInputError(f"{pair.name}: only open-loop position experiments are tuned so far, not {kind}")
    if o.structure == "pid":
        inner = controllers.pid(Ts)
    else:
        inner = law.inner_family(pair, params, Ts, o)
    outer = controllers.proportional()
    choice = o.instrument or ("oe" if kind == "open-loop" else "closed-loop")
    if choice == "closed-loop" and kind == "open-loop":
        raise TuningInputError("instrument 'closed-loop' is for closed-loop data; this experiment is open-loop")
    if choice in ("oe", "arx", "none") and kind != "open-loop":
        raise TuningInputError(
            f"instrument {choice!r} on {kind} data is biased by the fed-back noise: use 'closed-loop'"
        )
    if choice == "oe":
        instrument = vrft.OE(*o.oe)
    elif choice == "arx":
        instrument = vrft.ARX(o.arx[0], o.arx[1])
    elif choice == "none":
        instrument = None
    if choice != "closed-loop":
        delay = max(identify.estimate_delay(signals["u"], signals["y_inner"], 5, 5) - 1, 0)
    else:
        cd_family, theta_d = law.flown(pair, params, Ts, version)
        att_p = law.attitude_gain(params, pair.axis)
        cd = ((cd_family, theta_d), (outer, [att_p])) if att_p > 0 else (cd_family, theta_d)
        if kind == "closed-loop-input":
            excitation, where = law.input_excitation(signals, pair, params, Ts), "input"
        else:
            excitation, where = law.reference_excitation(signals, att_p), "reference"
        identification = law.closed_loop_identification
        delay = _closed_loop_delay(signals, excitation, Ts, identification)
        instrument = vrft.ClosedLoop(excitation, cd, where=where, delay=delay, identification=identification)
    name = choice if instrument is None else instrument.describe()
    return _Plan(law, pair, inner, outer, instrument, name, o, delay, Ts, version, params)


MIN_SAMPLES = 500  # 2 s at 250 Hz: fewer cannot show a rate loop's dynamics and its slow modes
SATURATION_REFUSED = 0.05  # of the record's samples with |u| at the normalised output's limit
SATURATION_WARNED = 0.005


def _check_record(signals: Mapping[str, np.ndarray], Ts: float, pair: LoopPair) -> tuple[str, ...]:
    """Refuse a record no tuning can use (too short, constant, saturated), naming why; warnings for the rest.

    ``u`` of an attitude pair is the normalised torque (−1..1 on PX4 and ArduPilot): a record that sits
    at ±1 was clipped by the mixer, so the plant saw less than the log says.
    """
    names = [r for r in ("u", "y_inner", "y_outer") if r in signals]
    n = min(np.asarray(signals[r]).size for r in names)
    if n < MIN_SAMPLES:
        raise TuningInputError(
            f"the record has {n} samples ({n * Ts:.2f} s): a tuning needs {MIN_SAMPLES} at least "
            f"({MIN_SAMPLES * Ts:.1f} s at this rate); choose a longer window"
        )
    for role in names:
        values = np.asarray(signals[role], dtype=float)
        if np.all(np.isfinite(values)) and np.ptp(values) == 0:
            raise TuningInputError(
                f"{role} is constant over the window ({values[0]:g}): nothing excites the loop there; choose the "
                "experiment's window (or check that the log records the channel)"
            )
    if pair.family != "attitude":
        return ()
    u = np.asarray(signals["u"], dtype=float)
    clipped = float(np.mean(np.abs(u[np.isfinite(u)]) >= 0.999)) if np.isfinite(u).any() else 0.0
    what = f"the torque setpoint sits at its limit (±1) in {100 * clipped:.1f} % of the record"
    if clipped > SATURATION_REFUSED:
        raise TuningInputError(
            f"{what}: the mixer clipped it, so the plant saw less than the log says; fly a smaller excitation"
        )
    return (f"{what}: those samples are not what the plant saw",) if clipped > SATURATION_WARNED else ()


def _closed_loop_delay(signals, excitation: np.ndarray, Ts: float, identification: str) -> int:
    """The plant's input delay in samples, less the one a ZOH adds, from closed-loop data.

    On a sweep, the frequency-domain fit's delay (:func:`tuning.frf.sweep_model`). Otherwise
    ARX's, from 1 sample up: the controller's feedthrough (u_k reacting to y_k) makes nk = 0 fit
    the controller's inverse instead of the plant.
    """
    from . import frf, identify

    if identification == "sweep":
        try:
            nk = frf.sweep_model(excitation, signals["u"], signals["y_inner"], Ts).nk
        except NotIdentifiableError as exc:
            raise TuningInputError(f"the sweep gives no plant model: {exc}") from exc
    else:
        nk = identify.estimate_delay(signals["u"], signals["y_inner"], 5, 5, min_delay=1)
    return max(nk - 1, 0)


def _auto_reference(family: str, which: str) -> LoopReference:
    if which == "outer":
        return LoopReference(None, 0.7)
    if family == "position":
        return LoopReference(None, 0.7, zero_ratio=_VELOCITY_ZERO_RATIO)
    return LoopReference(None, 0.5)


def _model(ref: LoopReference, wn: float, plan: _Plan):
    from . import reference

    d = plan.delay if ref.delay is None else round(ref.delay / plan.Ts)
    return reference.second_order(wn, ref.zeta, plan.Ts, delay=d, pole=ref.pole, zero=ref.zero_at(wn))


def _outer_wn(ref_o: LoopReference, wn_i: float) -> float:
    return AUTO_OUTER_RATIO * wn_i if ref_o.wn is None else float(ref_o.wn)


def _weight(w: tuple[int, float] | None, Ts: float):
    from . import reference

    return None if w is None else reference.butterworth(w[0], w[1], Ts)


def _default_outer_weight(family: str, Ts: float):
    """Thesis tables 6.1 and 6.9: W_o a 9th-order Butterworth at 200 rad/s (attitude), 80 rad/s (position)."""
    from . import reference

    return reference.butterworth(9, 200.0 if family == "attitude" else 80.0, Ts)


# --------------------------------------------------------------------------- tuning
def tune_with(
    law: AutopilotLaw,
    loop: str,
    kind: str,
    signals: Mapping[str, np.ndarray],
    Ts: float,
    parameters: Mapping[str, float],
    version: str,
    options: CascadeOptions | None = None,
) -> CascadeTuning:
    """Tune a loop pair flown by ``law``'s autopilot from one experiment's record; raising is a "failed" result.

    The autopilots' own entry points (:func:`tuning.px4_cascade.tune`,
    :func:`tuning.ardupilot_cascade.tune`) document the arguments and carry the examples.
    """
    o = options or CascadeOptions()
    pair = loop_pair(loop)
    params = {k: float(v) for k, v in parameters.items()}
    started = time.perf_counter()
    try:
        if not pair.tuned:
            raise TuningInputError(f"{pair.name}: {pair.not_tuned}")
        warnings = _check_record(signals, Ts, pair)
        plan = _plan(law, pair, kind, signals, Ts, params, version, o)
        result, models, trace = _tune_cascade(signals, plan)
    except (TuningInputError, NonMinimumPhaseError, ValueError) as exc:
        return CascadeTuning(method=o.method, status="failed", reason=str(exc))
    out = _outcome(plan, result, models, trace, time.perf_counter() - started)
    if warnings:
        out = replace(out, warnings=(*warnings, *out.warnings))
    return out


def _tune_cascade(signals, plan: _Plan):
    """Cascade VRFT (or CbT) at the given reference models, or at the automatic ones."""
    from . import cascade, reference

    o, Ts, family = plan.options, plan.Ts, plan.pair.family

    def run(Mi, Mo):
        kwargs = dict(
            inner=plan.inner,
            outer=plan.outer,
            Wi=_weight(o.inner_weight, Ts),
            Wo=_weight(o.outer_weight, Ts) if o.outer_weight else _default_outer_weight(family, Ts),
            method=o.method,
            certify=o.certify,
        )
        if o.method == "vrft":
            kwargs["instrument"] = plan.instrument
            kwargs["closed_loop_identification"] = plan.law.closed_loop_identification
            # a filtered D term keeps VRFT's criterion off J_MR: close the gap on the data's model
            kwargs["refine"] = o.refine and plan.inner.autopilot_law and not plan.position
        if plan.position:
            kwargs.update(inner_plant_integrates=True, inner_output_rate=signals.get("y_inner_dot"))
        return cascade.tune(signals["u"], signals["y_inner"], signals["y_outer"], Mi, Mo, **kwargs)

    def at(wn_i: float):
        return run(_model(ref_i, wn_i, plan), _model(ref_o, _outer_wn(ref_o, wn_i), plan))

    ref_i = o.inner or _auto_reference(family, "inner")
    ref_o = o.outer or _auto_reference(family, "outer")
    trace = ()
    if ref_i.wn is None:
        lo, hi = ref_i.bounds or AUTO_BOUNDS["yaw" if plan.pair.axis == "yaw" else family]

        def attempt(wn: float):
            result = at(wn)
            _within_ranges_above(result, plan)
            return result

        expected = 2 + int(np.ceil(np.log2(np.log(hi / lo) / np.log(1.0 + _SEARCH_RTOL))))  # the bisection's steps
        made = iter(range(1, 1000))

        def shown(step) -> None:
            if o.on_search_step is not None:
                o.on_search_step(next(made), expected, step)

        search = reference.search_bandwidth(attempt, bounds=(lo, hi), rtol=_SEARCH_RTOL, on_step=shown)
        trace = search.trace
        if search.wn is None:
            raise ValueError(_nothing_certified(search.trace, lo, hi, plan.law.closed_loop_identification == "sweep"))
        wn_i, result = _with_margins(at, AUTO_FRACTION * search.wn, lo)
    else:
        wn_i = float(ref_i.wn)
        result = at(wn_i)
    wn_o = _outer_wn(ref_o, wn_i)
    return result, {"inner": (ref_i, wn_i), "outer": (ref_o, wn_o)}, trace


def _with_margins(at, wn: float, lowest: float):
    """(ω_n, result) at ``wn``, or slower in steps of 10 % while the tuned rate loop lacks the margins a
    recommendation needs on the data's model (:mod:`tuning.scorecard`) and the slower cascade stays certified."""
    from . import scorecard

    result = at(wn)
    for _ in range(_MARGIN_STEPS):
        model = result.plant_model
        if model is None or not result.inner.family.autopilot_law:
            break
        s = scorecard.score(model, result.inner.family, result.inner.theta)
        if s.phase_margin >= scorecard.MIN_PHASE_MARGIN and s.gain_margin >= scorecard.MIN_GAIN_MARGIN:
            break
        slower = at(max(0.9 * wn, lowest))
        if not (slower.inner.certificate.passed and slower.outer.certificate.passed) or wn <= lowest:
            break
        wn, result = max(0.9 * wn, lowest), slower
    return wn, result


def _nothing_certified(trace, lo: float, hi: float, sweep: bool = False) -> str:
    """Why the search found no ω_n: the verdict at the slowest ω_n tried, and what would change it.

    ``sweep``: the experiment is a frequency sweep (ArduPilot's SYSTEMID chirp), advised in its terms.
    """
    slowest = min(trace, key=lambda s: s.wn) if trace else None
    if slowest is None:
        return f"no ω_n in {lo:g}–{hi:g} rad/s was tried: give the reference models in a spec"
    why = slowest.reason or slowest.status
    if "resolve" in why or "below" in why:
        advice = (
            "a longer sweep starting lower (SID_T_REC, SID_F_START_HZ)"
            if sweep
            else "a longer experiment, or more low-frequency excitation (a longer PRBS hold)"
        )
    elif "crossover" in why or "fewer than three" in why:
        advice = (
            "a sweep that reaches past twice the loop's crossover (SID_F_STOP_HZ), and a longer SID_T_REC"
            if sweep
            else "excitation up to the loop's crossover (a shorter PRBS hold) and a longer experiment"
        )
    elif "documented range" in why:
        advice = "a reference model that needs gains inside the documented ranges (a spec with its ω_n)"
    else:
        advice = "a longer experiment with more low-frequency excitation, or reference models in a spec"
    return (
        f"no ω_n in {lo:g}–{hi:g} rad/s gives a cascade that passes both certificates; at the slowest tried, "
        f"ω_n = {slowest.wn:.3g} rad/s: {why}. What would change it: {advice}; or give the reference models in "
        "a spec ([experiment.tuning] inner.reference = { wn = …, zeta = … })"
    )


def _within_ranges_above(result, plan: _Plan) -> None:
    """Raise ValueError when a gain exceeds its documented maximum (the search then counts ω_n as too fast).

    Only the upper bounds: gains grow with ω_n, so an attempt above a maximum is too fast, while one
    below a minimum is left to the run's status (the bisection needs "fails above, passes below").
    One exception, also too fast: the rate loop's P or I driven to zero (the refinement's bound), the
    sign that M lies beyond what the family reaches on these data — seen on a sweep at 105–150 rad/s,
    where P and I collapse, D alone remains, and the certificates still pass on the excited band.
    """
    if not result.inner.family.autopilot_law:
        return
    collapsed = [n for n in ("kp", "ki") if n in result.inner.gains and result.inner.gains[n] <= _COLLAPSED]
    if collapsed and plan.pair.family == "attitude":
        raise ValueError(
            f"the rate loop's {' and '.join(n[1].upper() for n in collapsed)} fell to zero: the reference model "
            "is beyond what the rate law reaches on these data"
        )
    gains, _ = _autopilot_gains(result, plan)
    above = [v for v in plan.law.violations(gains, plan.version) if v.above]
    if above:
        raise ValueError("; ".join(v.describe() for v in above))


# --------------------------------------------------------------------------- the outcome
def _outcome(plan: _Plan, result, models, trace, seconds: float) -> CascadeTuning:
    params = plan.params
    certs = {"inner": result.inner.certificate, "outer": result.outer.certificate}
    statuses = {c.status for c in certs.values()}
    flyable = result.inner.family.autopilot_law
    if not flyable:
        status = "comparison only"
        reason = f"the SISO PID differentiates the setpoint: stock {plan.law.name} cannot fly it"
    elif statuses == {"pass"}:
        status, reason = "recommended", "both loops certified: " + "; ".join(c.reason for c in certs.values())
    elif "fail" in statuses:
        status = "rejected"
        reason = "; ".join(f"{k}: {c.reason}" for k, c in certs.items() if c.status == "fail")
    else:
        status = "uncertified"
        reason = "; ".join(f"{k}: {c.reason}" for k, c in certs.items() if c.status != "pass")
    gains, gain_loops = _autopilot_gains(result, plan) if flyable else ({}, {})
    # a gain the autopilot refuses decides first: such a run cannot fly, however it would score
    out_of_range = plan.law.violations(gains, plan.version)
    if status == "recommended" and out_of_range:
        status = "out of range"
        reason = (
            "; ".join(v.describe() for v in out_of_range)
            + f": both loops certified, but {plan.law.name} does not accept the value as documented (export refuses it "
            "unless --force); give a slower or faster reference model in a spec"
        )
    figures = _against_flown(result, plan) if status in ("recommended", "out of range") else None
    if status == "recommended" and figures is not None and not figures["judgement"].better:
        status, reason = "keep current", _keep_current_reason(figures, models, certs["inner"], trace)
    elif status == "recommended" and figures is not None and figures["judgement"].cause == "restores margin":
        reason = f"{reason}; {figures['judgement'].reason}"  # the run says so
    previous = {name: (float(params[name]) if name in params else None) for name in gains}
    margins = [float(c.margin) for c in certs.values() if np.isfinite(c.margin)]
    deltas = [float(c.delta) for c in certs.values() if np.isfinite(c.delta)]
    certificate = {
        "status": "pass" if statuses == {"pass"} else ("fail" if "fail" in statuses else "uncertified"),
        "passed": sum(c.status == "pass" for c in certs.values()) == 2,
        "margin": min(margins) if margins else None,
        "delta": max(deltas) if deltas else None,
    }
    metrics = {"cost_inner": result.inner.cost, "cost_outer": result.outer.cost, "seconds": seconds}
    predicted = _predicted_cost(result, models, plan)
    if predicted is not None:
        metrics["predicted_jmr_inner"] = predicted
    for k, c in certs.items():
        if np.isfinite(c.delta):
            metrics[f"certificate_delta_{k}"] = float(c.delta)
            metrics[f"certificate_margin_{k}"] = float(c.margin)
    for k, (_, wn) in models.items():
        metrics[f"wn_{k}"] = float(wn)
    if figures is not None:
        metrics.update(_scorecard_metrics(figures))
    warnings = tuple(f"inner: {w}" for w in result.inner.warnings) + tuple(f"outer: {w}" for w in result.outer.warnings)
    artefacts = {
        "warnings": list(warnings),
        "certificates": {k: _certificate_document(c) for k, c in certs.items()},
        "reference_models": {
            k: {
                "wn": wn,
                "zeta": ref.zeta,
                "delay_s": plan.delay * plan.Ts if ref.delay is None else ref.delay,
                "zero": ref.zero_at(wn),
                "pole": ref.pole,
            }
            for k, (ref, wn) in models.items()
        },
        "instrument": plan.instrument_name,
        "plant_model": _model_document(result.plant_model),
        "predicted_closed_loop": _predicted_closed_loop(result, plan),
        "scorecard": None
        if figures is None
        else {
            "tuned": figures["tuned"].document(),
            "flown": figures["flown"].document(),
            "better": figures["judgement"].better,
            "verdict": figures["judgement"].reason,
            "cause": figures["judgement"].cause,
        },
        "gains_tuned": {"inner": result.inner.gains, "outer": result.outer.gains},
        "bandwidth_search": [
            {"wn": s.wn, "passed": s.passed, "status": s.status, "margin": _finite(s.margin), "reason": s.reason}
            for s in trace
        ],
    }
    return CascadeTuning(
        method=f"{plan.options.method} ({plan.instrument_name})",
        status=status,
        reason=reason,
        gains=gains,
        previous=previous,
        gain_loops=gain_loops,
        certificate=certificate,
        warnings=warnings,
        metrics=metrics,
        artefacts=artefacts,
    )


def _certificate_document(c) -> dict:
    return {
        "status": c.status,
        "reason": c.reason,
        "assumptions": list(c.assumptions),
        "delta": _finite(c.delta),
        "margin": _finite(c.margin),
        "band": [_finite(x) for x in c.band],
        "binding_frequency": _finite(c.binding_frequency),
        "threshold": c.threshold,
        "confidence": c.confidence,
        "curve": {
            "w": [round(w, 4) for w, _ in c.curve],
            "delta": [round(d, 5) for _, d in c.curve],
            "upper": [round(b, 5) for _, b in c.bounds],
        },
    }


def _against_flown(result, plan: _Plan) -> dict | None:
    """The tuned and the flown rate loop scored on the certificates' model, and the judgement between them."""
    from . import scorecard

    model = result.plant_model
    if model is None or plan.position:
        return None
    try:
        flown_family, theta_flown = plan.law.flown(plan.pair, plan.params, plan.Ts, plan.version)
    except TuningInputError:
        return None
    tuned = scorecard.score(model, result.inner.family, result.inner.theta)
    flown = scorecard.score(model, flown_family, theta_flown)
    return {"tuned": tuned, "flown": flown, "judgement": scorecard.judge(tuned, flown)}


def _scorecard_metrics(figures: dict) -> dict[str, float]:
    """The scorecard's figures as run metrics: ``crossover_inner``, ``…_flown`` and the rest."""
    out = {}
    for name in ("crossover", "phase_margin", "gain_margin", "rise_time", "overshoot", "disturbance_peak"):
        for which, suffix in (("tuned", ""), ("flown", "_flown")):
            value = float(getattr(figures[which], name))
            if np.isfinite(value):
                out[f"{name}_inner{suffix}"] = value
    return out


def _keep_current_reason(figures: dict, models: dict, inner_certificate, trace=()) -> str:
    flown = figures["flown"]
    wn_i = models["inner"][1]
    reach = inner_certificate.band[1]
    needed = 2 * flown.crossover
    head = (
        f"{figures['judgement'].reason}: keep the current gains. These data certified ω_n = {wn_i:.3g} rad/s and "
        f"excite up to {reach:.3g} rad/s"
    )
    if figures["judgement"].cause != "slower":  # margins, not speed, stop it: a better damped model would do
        return f"{head}; a reference model with more damping (a spec's inner.reference zeta) would keep the margins"
    if reach < needed:
        return (
            f"{head}; an experiment exciting up to {needed:.3g} rad/s (shorter steps or PRBS hold, more amplitude, "
            "a longer record) would allow gains at least as fast"
        )
    failed = sorted((s for s in trace if not s.passed), key=lambda s: s.wn)
    stop = f": at ω_n = {failed[0].wn:.3g} rad/s, {failed[0].reason or failed[0].status}" if failed else ""
    return (
        f"{head}, past twice the flown crossover: the excitation is not what stops it; the certificates fail for "
        f"faster reference models{stop}. A longer record (more averages at the binding frequency) or more amplitude "
        "would let the data certify faster gains"
    )


def _autopilot_gains(result, plan: _Plan) -> tuple[dict[str, float], dict[str, str]]:
    """The tuned cascade as the autopilot's parameters {name: value}, and the loop each belongs to."""
    return plan.law.parameters(result, plan.pair, plan.params, plan.version)


def _model_document(model) -> dict | None:
    """The certificates' plant model u → y_i as JSON: (num, den) of a transfer function, or (A, B, C, D)
    of a state-space one (a velocity loop's acceleration model followed by its integrator)."""
    import control

    if model is None:
        return None
    if isinstance(model, control.TransferFunction):
        return {
            "num": np.asarray(model.num[0][0], float).tolist(),
            "den": np.asarray(model.den[0][0], float).tolist(),
            "dt": float(model.dt),
            "structure": getattr(model, "structure", None),
        }
    return {"state_space": [np.asarray(m, float).tolist() for m in (model.A, model.B, model.C, model.D)]}


def model_from_document(document: dict):
    """The model an artefact keeps (``plant_model``, ``predicted_closed_loop``'s loops), as python-control's object.

    Examples
    --------
    >>> T = model_from_document({"num": [0.5], "den": [1.0, -0.5], "dt": 0.004})
    >>> float(T.dt), round(float(T.dcgain()), 6)
    (0.004, 1.0)
    """
    import control

    if "state_space" in document:
        return control.ss(*document["state_space"])
    return control.tf(document["num"], document["den"], document["dt"])


def reference_from_document(document: dict, Ts: float):
    """An artefact's reference model (``reference_models[role]``: ω_n, ζ, delay in s, zero, pole) at ``Ts``.

    Examples
    --------
    >>> M = reference_from_document({"wn": 56.0, "zeta": 0.33, "delay_s": 0.02, "zero": None, "pole": None}, 0.004)
    >>> [round(float(c), 4) for c in M.num[0][0]]
    [0.0238, 0.0227]
    """
    from . import reference

    return reference.second_order(
        document["wn"], document["zeta"], Ts, delay=round(document["delay_s"] / Ts), pole=document.get("pole"),
        zero=document.get("zero"),
    )  # fmt: skip


def _predicted_cost(result, models, plan: _Plan) -> float | None:
    """J_MR of the tuned inner loop on the certificates' model against M_i (mean |T − M|², uniform grid)."""
    import control

    from . import validate

    model = result.plant_model
    if not isinstance(model, control.TransferFunction):
        return None
    ref, wn = models["inner"]
    T = validate.closed_loop(model, result.inner.family, result.inner.theta)
    if not validate.is_stable(T):
        return None
    return float(validate.model_matching_cost(T, _model(ref, wn, plan)))


def _predicted_closed_loop(result, plan: _Plan) -> dict | None:
    """The tuned loops predicted on the certificates' model, as transfer functions: what a field check expects.

    {"inner": T_i (rate setpoint → rate), "outer": T_o (attitude setpoint → attitude, the whole
    cascade)}, each as {"num", "dt", "den"}, unstable ones too (a report shows their poles); None
    for a position pair or a state-space model.
    """
    import control

    from . import validate

    model = result.plant_model
    if plan.position or not isinstance(model, control.TransferFunction):
        return None
    integrator = control.TransferFunction([plan.Ts], [1.0, -1.0], plan.Ts)  # rate → angle, ZOH
    Ti, To = validate.cascade_closed_loop(
        model, integrator, result.inner.family, result.inner.theta, result.outer.family, result.outer.theta
    )
    return {k: _model_document(T) for k, T in (("inner", Ti), ("outer", To))}


def predict_flown(
    law: AutopilotLaw, loop: str, parameters: Mapping[str, float], plant: dict, version: str
) -> dict[str, object] | None:
    """The gains in force of ``parameters`` predicted on a plant model another run identified: what they deliver.

    A flight of gains ddtune did not tune (the autopilot's defaults, its own autotuner's) is held
    to this prediction by a field check. ``plant`` is a run's artefact ``plant_model`` (a transfer
    function at the rate loop's sample time), ``loop`` an attitude pair. Returns ``{"inner": T_i,
    "outer": T_o}`` (rate setpoint → rate, attitude setpoint → attitude through the cascade) as
    python-control transfer functions, or None when the model is not a transfer function or the
    parameters lack a gain the law needs.

    Examples
    --------
    PX4's default pitch gains on a first-order rate plant: both loops follow their setpoints at DC.

    >>> from tuning import px4_cascade
    >>> plant = {"num": [0.0, 0.02], "den": [1.0, -0.99], "dt": 0.004}
    >>> flown = {"MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003, "MC_PITCH_P": 6.5}
    >>> T = px4_cascade.predict_flown("pitch-attitude", {**flown, "IMU_DGYRO_CUTOFF": 30.0}, plant)
    >>> round(float(T["inner"].dcgain()), 6), round(float(T["outer"].dcgain()), 6)
    (1.0, 1.0)
    """
    import control

    from . import controllers, validate
    from .loops import loop_pair

    pair = loop_pair(loop)
    model = model_from_document(plant)
    if pair.family != "attitude" or not isinstance(model, control.TransferFunction):
        return None
    Ts = float(model.dt)
    params = dict(parameters)
    try:
        family, theta = law.flown(pair, params, Ts, version)
    except TuningInputError:
        return None
    integrator = control.TransferFunction([Ts], [1.0, -1.0], Ts)  # rate → angle, ZOH
    Ti, To = validate.cascade_closed_loop(
        model, integrator, family, theta, controllers.proportional(), [law.attitude_gain(params, pair.axis)]
    )
    return {"inner": Ti, "outer": To}


def _finite(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None
