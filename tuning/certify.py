"""Data-driven stability certificate for a tuned controller (small gain, van Heusden–Karimi–Bonvin).

The test (van Heusden, Karimi & Bonvin 2011): for a stable plant G, a controller K and any
stable M whose 1 − M vanishes at K's unstable poles, Δ = M − K·G·(1 − M) stable with ‖Δ‖∞ < 1
means K stabilises G — because 1 + KG = (1 − Δ)/(1 − M). Δ is measurable without G: with data
y = G·u + ν, the signal ε = M·u − K·(1 − M)·y equals Δ·u plus noise, so Δ(e^{jω}) is the
cross-spectral ratio Φ_uε/Φ_u (or Φ_xε/Φ_xu with an exogenous excitation x in closed loop).

ddtune picks M as the closed loop K makes with a plant model identified from the same data,
M_c = KĜ/(1 + KĜ): then Δ = M_c·(Ĝ − G)/Ĝ, the model error weighted by the complementary
sensitivity, and the test reads "the data confirm that the loop K closes on the model is robust
to what the model got wrong". The reference model the controller was tuned for is a poor choice
here: Δ = (M − T)(1 + KG) is amplified wherever the loop gain is large (plant (6.5)'s lightly
damped mode gives ‖Δ‖∞ > 3 for every controller, stable or not).

Why this test and not the unfalsification estimate ‖QΔ_Q‖∞: it needs no input-sensitivity
model Q, so it applies to every tuning (VRFT, CbT, unfalsification, cascades, closed loop).

Which frequencies decide. The supremum is taken where the excitation has power: Welch bins of the
usual segments (512 samples: 3.07 rad/s and up at 250 Hz) and, below them, bins of segments a
quarter of the record long (0.42 rad/s and up on 60 s), where a PI loop's slow mode lives — the
integrator closing onto a slow plant zero (plant (6.5): zero at z = 0.9976, closed-loop pole near
0.9986, 0.36 rad/s). The data say nothing about slower modes.

How the verdict rests on statistics. Each bin's Δ̂ carries its confidence bound
(:mod:`tuning.confidence`: the Welch segments' residuals, F-distributed), at level ``confidence``
(95 %). A bin whose bound is wider than ±``RESOLUTION``·threshold cannot decide and is left out
(listed among the assumptions): typically the lowest bins of the long segments, with seven
averages, where one noisy realisation used to flip the verdict with the seed. "pass" needs every
resolved bin's upper bound below the threshold; "fail" needs some bin's lower bound above it, at
the level taken over all bins at once (Bonferroni), so that one unlucky bin among hundreds does
not reject; anything between is "uncertified", naming the frequencies and the record that would
decide them. For a sweep, bins below its start frequency (``lowest``) are left out: they hold
only what leaks from the sweep's low end.

Closed-loop modes the data cannot resolve. M_c must be stable for the test to apply, and K
closing an unstable loop on Ĝ is no proof that it destabilises G when the unstable mode is slower
than the lowest frequency the record resolves: its side of the unit circle is then decided by Ĝ
where no data constrain it (an OE fit that put the slow zero at z = 1.0001 instead of 0.9976
made the integrator's pole |z| = 1.0001 — the loop "unstable" on the model, stable on the
plant). So the verdict on an unstable model loop is:

* a mode at or above the resolved band's lower edge (|ln p|/Ts ≥ ω_min): "fail", since the
  model is confirmed by the data there;
* every unstable mode below ω_min: "uncertified", naming the mode and the record (length,
  excitation down to the mode's frequency) that would decide it. Never "pass": a controller that
  destabilises the plant through exactly such a slow mode (an integral gain of the wrong sign)
  would look the same.

A stable model loop is certified as before; its modes below ω_min (if any) are listed among the
assumptions ("their stability is the model's"). The model itself is fitted without assuming the
plant at rest at the record's first sample (:func:`tuning.identify.oe` fits the initial state),
which is what put the slow zero right on logs that are experiment from their first sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import control
import numpy as np

from . import identify
from ._lti import (
    as_poly,
    as_state_space,
    check_signals,
    excited_band,
    feedback_filters,
    welch_segment,
)
from ._lti import crossover as loop_crossover
from .confidence import gain_estimate
from .controllers import ControllerFamily
from .exceptions import NotIdentifiableError

__all__ = ["RESOLUTION", "Certificate", "check", "plant_model", "uncertified"]

RESOLUTION = 0.35  # a frequency decides when its bound is within ±RESOLUTION·threshold of the estimate


@dataclass(frozen=True)
class Certificate:
    """The verdict of :func:`check`.

    Attributes
    ----------
    status : {"pass", "fail", "uncertified"}
        "pass" only when the upper confidence bound of |Δ| is below ``threshold`` at every resolved
        frequency; "fail" only when a lower bound (Bonferroni over the frequencies) is above it;
        "uncertified" otherwise, or when the data or the plant's structure cannot support a
        small-gain argument (never read it as stable).
    delta : float
        The estimated ‖Δ‖∞ over the resolved frequencies (nan when not computed).
    margin : float
        threshold − the binding bound: how far inside the test the controller is (negative: outside).
    threshold : float
        The small-gain bound |Δ| must stay under (0.95).
    band : (float, float)
        Frequencies [rad/s] the supremum was taken over: where the excitation has power.
    binding_frequency : float
        Where the supremum is reached [rad/s].
    reason : str
        One sentence a control engineer can act on.
    assumptions : tuple of str
        What the verdict rests on.
    curve : tuple of (float, float)
        (frequency [rad/s], estimated |Δ(e^{jωTs})|) at every frequency the supremum was taken
        over, by frequency: what a report plots against ``threshold`` (empty when not computed).
    bounds : tuple of (float, float)
        (frequency [rad/s], upper confidence bound of |Δ|) at the same frequencies.
    confidence : float
        The level of each frequency's bound (1 − α of :meth:`tuning.confidence.GainEstimate.radius`).
    """

    status: str
    delta: float
    margin: float
    threshold: float
    band: tuple[float, float]
    binding_frequency: float
    reason: str
    assumptions: tuple[str, ...] = field(default=())
    curve: tuple[tuple[float, float], ...] = field(default=(), repr=False)
    bounds: tuple[tuple[float, float], ...] = field(default=(), repr=False)
    confidence: float = 0.95

    @property
    def passed(self) -> bool:
        return self.status == "pass"


def check(
    u: np.ndarray,
    y: np.ndarray,
    family: ControllerFamily,
    theta: Sequence[float],
    Ts: float,
    *,
    model: control.TransferFunction | None = None,
    excitation: np.ndarray | None = None,
    integrator: control.TransferFunction | None = None,
    plant_integrates: bool = False,
    threshold: float = 0.95,
    confidence: float = 0.95,
    orders: tuple[int, int] = (5, 5),
    power_floor: float = 1e-2,
    nperseg: int = 512,
    lowest: float | None = None,
) -> Certificate:
    """Certify from data that the feedback part of ``family(θ)`` stabilises the plant behind (u, y).

    Parameters
    ----------
    u, y : array_like
        The loop's plant input and measured output (for a cascade's outer loop: r̄_i and the
        inner output y_i, with ``integrator`` the y_i → y_o integrator).
    family, theta : ControllerFamily, array_like
        The controller. For the two-input PX4 structure only the feedback path C_y enters the
        loop's stability (feed-forward and the reference path do not), so K = C_y.
    Ts : float
        Sample time.
    model : control.TransferFunction or control.StateSpace, optional
        Ĝ for M_c (strictly proper). None: :func:`plant_model` of (u, y) (OE in open loop, PBSID when
        ``excitation`` is given).
    excitation : array_like, optional
        An exogenous signal x that drives u but not the noise: the injected ū of a closed-loop
        experiment, or the open-loop u when certifying a cascade's outer loop, whose input r̄_i
        carries the inner loop's noise. Δ is then estimated as Φ_xε/Φ_xu, which that noise does
        not bias; without it, as Φ_uε/Φ_uu.
    integrator : control.TransferFunction, optional
        A pure integrator between the loop's plant and the controlled output, moved into the
        controller (K = C·I) so that the plant left, u → y, is stable (the attitude loop:
        r̄_i → q is the stable inner closed loop, θ = ∫q).
    plant_integrates : bool
        The plant u → y itself integrates and no factorisation is given: the small-gain theorem
        does not apply and the result is "uncertified".
    threshold : float
        The small-gain bound |Δ| must stay under (0.95: a margin for what the linear test leaves out).
    confidence : float
        The level of each frequency's confidence bound (:mod:`tuning.confidence`).
    orders, power_floor, nperseg
        OE orders (nb, nf); the excited band is where the excitation's smoothed spectrum is at
        least ``power_floor`` of its peak; Welch segment length of the spectral estimates.
    lowest : float, optional
        The lowest frequency [rad/s] the experiment excites by design (a sweep's start): below it
        the long segments see only what leaks from the sweep's low end, where the closed loop's
        sensitivity changes fast, and Δ's estimate there is biased. Those bins are left out (the
        verdict there rests on the model).

    Returns
    -------
    Certificate

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> from tuning import certify, controllers
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal(8000)
    >>> y = signal.lfilter([0, 0.1], [1, -0.9], u) + 0.01 * rng.standard_normal(8000)
    >>> fam = controllers.pid(0.01, "pi")
    >>> certify.check(u, y, fam, [2.0, 5.0], 0.01).status
    'pass'
    >>> certify.check(u, y, fam, [25.0, 5.0], 0.01).status      # kp = 25 destabilises 0.1/(z − 0.9)
    'fail'
    """
    sig = check_signals(u=u, y=y) if excitation is None else check_signals(u=u, y=y, excitation=excitation)
    u, y = sig["u"], sig["y"]
    assumptions = [
        "the plant u → y is linear, time-invariant and stable over the experiment",
        "the loop's behaviour outside the excited band is no worse than inside it",
    ]
    if plant_integrates and integrator is None:
        return _undecided(
            "the plant integrates and no stable remainder was given: small gain does not apply", threshold, assumptions
        )
    (_, Dc), (Ny, _) = family.paths(theta)
    K = (Ny, Dc)
    if integrator is not None:
        Ni, Di = as_poly(integrator, "integrator")
        K = (np.polymul(Ny, Ni), np.polymul(Dc, Di))
        assumptions.append("the controlled output is the integral of y (the integrator sits in K)")
    if model is None:
        try:
            model = plant_model(u, y, Ts, excitation=excitation, orders=orders)
        except NotIdentifiableError as exc:
            return _undecided(f"no plant model could be identified to build M_c: {exc}", threshold, assumptions)
    G = as_state_space(model, "model")
    x = u if excitation is None else sig["excitation"]
    nper = welch_segment(u.size, nperseg)
    w, band = excited_band(x, Ts, power_floor, nper)
    if lowest is not None:
        band &= w >= lowest
    if band.sum() < 3:
        return _undecided(
            "the excitation has power at fewer than three frequencies: excite a wider band", threshold, assumptions
        )
    wb = w[band]
    lo, hi = float(wb.min()), float(wb.max())
    # The data must reach past where the loop KĜ crosses over: that is where stability is decided
    # (and, unexcited, the model itself is guesswork there).
    crossover = _crossover(K, G, Ts)
    if hi < min(2.0 * crossover, 0.8 * np.pi / Ts):
        return _undecided(
            f"the excitation stops at {hi:.3g} rad/s, short of twice the loop's crossover ({crossover:.3g} "
            "rad/s): the data do not cover where stability is decided",
            threshold,
            assumptions,
            (lo, hi),
        )
    # Below the band, long Welch segments still resolve what the excitation carries there: the
    # slow closed-loop modes (an integrator closing onto a slow plant zero) are decided there.
    nper_long = _long_segment(u.size, nper)
    w_long, band_long = excited_band(x, Ts, power_floor, nper_long)
    below = band_long & (w_long < lo) & (w_long >= (lowest or 0.0))
    resolved = float(w_long[below].min()) if below.any() else lo
    # M_c = KĜ/(1 + KĜ) and K(1 − M_c) = K/(1 + KĜ), from the interconnection's eigenvalues
    poles, closed_loop, sensitivity = feedback_filters(K, G)
    modes = poles[np.abs(poles) > 0]
    moduli, rates = np.abs(modes), np.abs(np.log(modes)) / Ts  # |z| and |s| [rad/s] of each mode
    if np.any(moduli >= 1.0):
        return _unstable_model_loop(moduli, rates, resolved, lo, hi, u.size * Ts, threshold, assumptions)
    slow = rates < resolved
    if np.any(slow):
        assumptions.append(
            f"the closed-loop modes slower than {resolved:.3g} rad/s (the slowest at {rates[slow].min():.3g} rad/s) "
            "are below what the data resolve: their stability is the model's"
        )
    # ε = M_c·u − K·(1 − M_c)·y
    eps = closed_loop(u) - sensitivity(y)
    short = gain_estimate(x, eps, u, Ts, nper)
    estimates = [(short, band)]
    if below.any():
        estimates.append((gain_estimate(x, eps, u, Ts, nper_long), below))
    return _verdict(estimates, threshold, confidence, u.size * Ts, hi, tuple(assumptions))


def _verdict(estimates, threshold: float, confidence: float, seconds: float, hi: float, assumptions) -> Certificate:
    """pass, fail or uncertified from the bins' confidence bounds (module docstring: which frequencies decide)."""
    alpha = 1.0 - confidence
    freqs = np.concatenate([e.w[m] for e, m in estimates])
    gain = np.concatenate([e.gain[m] for e, m in estimates])
    radius = np.concatenate([e.radius(alpha)[m] for e, m in estimates])
    averages = np.concatenate([np.full(int(m.sum()), e.averages) for e, m in estimates])
    order = np.argsort(freqs)
    freqs, gain, radius, averages = freqs[order], gain[order], radius[order], averages[order]
    # fail needs every bin's lower bound at once (Bonferroni): one noisy bin among a hundred must not reject
    alpha_fail = alpha / freqs.size
    fail_radius = np.concatenate([e.radius(alpha_fail)[m] for e, m in estimates])[order]
    lower, upper = np.maximum(gain - fail_radius, 0.0), gain + radius
    resolved = radius <= RESOLUTION * threshold
    curve = tuple((float(w), float(d)) for w, d in zip(freqs, gain, strict=True))
    bounds = tuple((float(w), float(b)) for w, b in zip(freqs, upper, strict=True))
    level = f"{100 * confidence:.0f} %"
    notes = [
        f"at each frequency the data resolve, |Δ| lies below the estimate's {level} upper bound "
        "(F-distributed error from the Welch segments' residuals)"
    ]
    if not resolved.all():
        loose = freqs[~resolved]
        notes.append(
            f"{loose.size} of {freqs.size} frequencies ({_span(loose)}) are estimated too loosely to decide "
            f"(bound wider than ±{RESOLUTION * threshold:.2f}): there the verdict rests on the model"
        )
    assumptions = (*assumptions, *notes)
    band = (float(freqs[resolved].min()) if resolved.any() else float("nan"), hi)
    if np.any(lower >= threshold):
        k = int(np.argmax(np.where(lower >= threshold, lower, -np.inf)))
        reason = (
            f"estimated ‖Δ‖∞ = {gain[k]:.3f} at {freqs[k]:.3g} rad/s, at least {lower[k]:.3f} ≥ {threshold:.2f} at "
            f"{level} over every frequency: the data do not confirm stability; relax the reference model or collect "
            "richer data"
        )
        return Certificate(
            "fail", float(gain[k]), threshold - float(lower[k]), threshold, band, float(freqs[k]), reason,
            assumptions, curve, bounds, confidence,
        )  # fmt: skip
    if resolved.sum() < 3:
        return Certificate(
            "uncertified", float("nan"), float("nan"), threshold, band, float("nan"),
            f"the data resolve Δ at {int(resolved.sum())} frequencies (bounds within ±{RESOLUTION * threshold:.2f}): "
            f"record longer or excite harder ({seconds:.0f} s were given)",
            assumptions, curve, bounds, confidence,
        )  # fmt: skip
    k = int(np.argmax(np.where(resolved, upper, -np.inf)))
    delta = float(np.max(gain[resolved]))
    if upper[k] < threshold:
        reason = (
            f"estimated ‖Δ‖∞ = {delta:.3f}, at most {upper[k]:.3f} < {threshold:.2f} at {level} "
            f"(binding at {freqs[k]:.3g} rad/s)"
        )
        return Certificate(
            "pass", delta, threshold - float(upper[k]), threshold, band, float(freqs[k]), reason, assumptions, curve,
            bounds, confidence,
        )  # fmt: skip
    open_bins = resolved & (upper >= threshold)
    # the radius shrinks as 1/√K: the record that would put the bound on one side of the threshold
    gap = np.abs(threshold - gain[open_bins])
    factor = float(np.max((radius[open_bins] / np.maximum(gap, 1e-3)) ** 2))
    needed = seconds * max(factor, 1.0)
    reason = (
        f"estimated ‖Δ‖∞ = {delta:.3f}, but the {level} bound reaches {upper[k]:.3f} ≥ {threshold:.2f} at "
        f"{_span(freqs[open_bins])} ({int(averages[k])} averages at {freqs[k]:.3g} rad/s): the data cannot decide "
        f"there. About {needed:.0f} s of the same excitation (now {seconds:.0f} s), or more excitation at those "
        "frequencies, would decide it"
    )
    return Certificate(
        "uncertified", delta, threshold - float(upper[k]), threshold, band, float(freqs[k]), reason, assumptions,
        curve, bounds, confidence,
    )  # fmt: skip


def _span(freqs: np.ndarray) -> str:
    """'0.409 rad/s' or '0.409–2.45 rad/s (5 frequencies)'."""
    if freqs.size == 1:
        return f"{freqs[0]:.3g} rad/s"
    return f"{freqs.min():.3g}–{freqs.max():.3g} rad/s ({freqs.size} frequencies)"


def plant_model(
    u: np.ndarray,
    y: np.ndarray,
    Ts: float,
    *,
    excitation: np.ndarray | None = None,
    orders: tuple[int, int] = (5, 5),
    identification: str = "pbsid",
) -> control.TransferFunction:
    """The plant model Ĝ that :func:`check` builds M_c from, identified once for many checks.

    Open-loop data: OE(nb, nf, nk) by Steiglitz–McBride, nk estimated (ARX, refined by OE fits);
    an unstable fit of the (assumed stable) plant lowers both orders until the fit is stable.
    Closed-loop data (``excitation`` given): PBSID of order nf, p = 40, since an OE or ARX fit
    is biased when u carries fed-back noise; for a frequency sweep (``identification="sweep"``)
    the excitation's cross-spectral ratio fitted in the frequency domain (:func:`tuning.frf.sweep_model`).

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> from tuning import certify
    >>> u = np.random.default_rng(1).standard_normal(4000)
    >>> y = signal.lfilter([0, 0, 0.2], [1, -0.8], u) + 0.01 * np.random.default_rng(2).standard_normal(4000)
    >>> G = certify.plant_model(u, y, 0.01, orders=(1, 1))
    >>> round(float(G.dcgain()), 2)
    1.0
    """
    sig = check_signals(u=u, y=y)
    nb, nf = orders
    if excitation is None:
        nk = identify.estimate_delay(sig["u"], sig["y"], nf, nb, output_error=True)
        # The test assumes a stable plant: an unstable fit (a slow mode placed just outside the
        # circle by noise) is the model's error, so the orders come down until the fit is stable.
        for lower in range(0, min(nb, nf)):
            model = identify.oe(sig["u"], sig["y"], nb - lower, nf - lower, nk, Ts)
            if np.max(np.abs(np.roots(np.asarray(model.den[0][0], float))), initial=0.0) < 1.0:
                if lower:
                    note = f"OE({nb},{nf}) was unstable: OE({nb - lower},{nf - lower}) used"
                    model.warnings = (*model.warnings, note)
                return model
        return model
    if identification == "sweep":
        from . import frf

        return frf.sweep_model(check_signals(excitation=excitation)["excitation"], sig["u"], sig["y"], Ts)
    nk = identify.estimate_delay(sig["u"], sig["y"], nf, nb)
    return identify.pbsid(sig["u"], sig["y"], nf, past=40, delay=max(nk - 1, 0), Ts=Ts).tf()


def uncertified(reason: str, threshold: float = 0.95) -> Certificate:
    """A certificate that says the data at hand cannot decide (never read as stable)."""
    return _undecided(reason, threshold, ())


def _long_segment(n: int, nperseg: int) -> int:
    """Welch segments for the low-frequency estimate: a quarter of the record (seven averages at half overlap)."""
    return max(nperseg, n // 4)


def _unstable_model_loop(moduli, rates, resolved: float, lo: float, hi: float, seconds: float, threshold, assumptions):
    """The verdict when K destabilises the model: "fail" only for a mode the data resolve."""
    unstable = moduli >= 1.0
    seen = unstable & (rates >= resolved)
    worst = int(np.argmax(np.where(unstable, moduli, -np.inf)))
    if np.any(seen):
        k = int(np.argmax(np.where(seen, moduli, -np.inf)))
        return Certificate(
            "fail",
            float("inf"),
            -float("inf"),
            threshold,
            (resolved, hi),
            float(rates[k]),
            f"the controller destabilises the plant model identified from the data (closed-loop pole at "
            f"|z| = {moduli[k]:.4g}, a mode at {rates[k]:.3g} rad/s, inside the {resolved:.3g}–{hi:.3g} rad/s "
            "the data resolve)",
            tuple(assumptions),
        )
    # Every unstable mode is slower than the record resolves: which side of the circle it falls is
    # decided by the model's guess at frequencies the data do not measure (a slow plant zero placed
    # at z = 1.0001 instead of 0.9976), so it is not evidence of instability — nor of stability.
    rate = float(rates[worst])
    needed = 8.0 * np.pi / max(rate, 1e-6)  # four segments of the mode's period
    return _undecided(
        f"the controller closes a loop on the identified model with a mode just outside the unit circle "
        f"(|z| = {moduli[worst]:.5g}, {rate:.3g} rad/s), slower than the lowest frequency these {seconds:.0f} s "
        f"of data resolve ({resolved:.3g} rad/s): its side of the circle is the model's guess. To decide it, "
        f"record at least {needed:.0f} s with excitation down to {rate:.2g} rad/s (a longer experiment, a longer "
        "PRBS hold), or check the slow dynamics (a plant zero near z = 1) against another experiment",
        threshold,
        assumptions,
        (resolved, hi),
    )


def _crossover(K, G, Ts: float) -> float:
    """The highest frequency [rad/s] where |K·G| crosses 1 (0 when it never reaches 1)."""
    return loop_crossover(K, G, np.linspace(1e-3, np.pi / Ts, 4096), Ts)[0]


def _undecided(reason: str, threshold: float, assumptions, band=(float("nan"), float("nan"))) -> Certificate:
    nan = float("nan")
    return Certificate("uncertified", nan, nan, threshold, band, nan, reason, tuple(assumptions))
