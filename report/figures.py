"""The reports' figures, drawn by matplotlib (Agg, no display) and returned as inline SVG text."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = [
    "bode_figure",
    "certificate_figure",
    "checks_figure",
    "gains_figure",
    "poles_figure",
    "search_figure",
    "step_figure",
    "time_history_figure",
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files, never a window
    import matplotlib.pyplot as plt

    return plt


def _svg(fig) -> str:
    """The figure as SVG markup (the XML header dropped: it sits inside an HTML page), then closed."""
    plt = _pyplot()
    buffer = io.StringIO()
    fig.savefig(buffer, format="svg", bbox_inches="tight")
    plt.close(fig)
    text = buffer.getvalue()
    return text[text.find("<svg") :]


def time_history_figure(
    t: np.ndarray, panels: Mapping[str, Mapping[str, np.ndarray]], window: tuple[float, float]
) -> str:
    """One panel per group of signals (``{"rate [rad/s]": {"q": …, "q_sp": …}}``) on ``t``, the window shaded."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(10, 1.8 * len(panels) + 0.6), squeeze=False)
    for ax, (title, signals) in zip(axes[:, 0], panels.items(), strict=True):
        for label, values in signals.items():
            ax.plot(t, values, lw=0.7, label=label, rasterized=True)  # 10⁴ points: pixels, not paths
        ax.axvspan(*window, color="tab:green", alpha=0.08, lw=0)
        ax.set_ylabel(title, fontsize=8)
        ax.legend(loc="upper right", fontsize=7, ncol=len(signals))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time in the log [s] (the experiment's window shaded)")
    return _svg(fig)


def bode_figure(curves: Mapping[str, object], title: str) -> str:
    """Magnitude [dB] and phase [°] of each discrete transfer function up to Nyquist, rad/s on a log axis."""
    import control

    plt = _pyplot()
    fig, (mag, phase) = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5))
    for label, T in curves.items():
        w = np.logspace(0, np.log10(0.999 * np.pi / float(T.dt)), 400)
        response = np.asarray(control.frequency_response(T, w).complex, dtype=complex).ravel()
        mag.semilogx(w, 20 * np.log10(np.maximum(np.abs(response), 1e-12)), label=label)
        phase.semilogx(w, np.degrees(np.unwrap(np.angle(response))), label=label)
    mag.set_ylabel("|T| [dB]")
    mag.set_title(title, fontsize=10)
    mag.legend(fontsize=8)
    phase.set_ylabel("phase [°]")
    phase.set_xlabel("ω [rad/s]")
    for ax in (mag, phase):
        ax.grid(alpha=0.3, which="both")
    return _svg(fig)


def step_figure(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str, band: Mapping | None = None) -> str:
    """Unit-step responses (``{label: (t, y)}``); ``band`` = {label: (t, low, high)} shades a spread."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for label, (t, lo, hi) in (band or {}).items():
        ax.fill_between(t, lo, hi, alpha=0.2, label=label)
    for label, (t, y) in curves.items():
        ax.plot(t, y, label=label)
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_xlabel("time after the step [s]")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _svg(fig)


def certificate_figure(
    w: Sequence[float],
    delta: Sequence[float],
    threshold: float,
    binding: float | None,
    title: str,
    upper: Sequence[float] | None = None,
    confidence: float | None = None,
) -> str:
    """The estimated |Δ(e^{jω})| and its upper confidence bound against the threshold, the binding frequency marked."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.0))
    ax.semilogx(w, delta, ".-", ms=3, label="estimated |Δ|")
    if upper:
        level = f"{100 * confidence:.0f} % " if confidence else ""
        ax.semilogx(w, upper, "-", lw=0.8, color="tab:orange", label=f"{level}upper bound")
    ax.axhline(threshold, color="tab:red", ls="--", label=f"threshold {threshold:.2f}")
    if binding is not None:
        ax.axvline(binding, color="tab:gray", ls=":", label=f"binding at {binding:.3g} rad/s")
    ax.set_xlabel("ω [rad/s] (the excited band)")
    ax.set_ylabel("|Δ|")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return _svg(fig)


def poles_figure(poles: Mapping[str, np.ndarray], title: str) -> str:
    """Closed-loop poles against the unit circle (outside it: unstable)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4, 4))
    theta = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(theta), np.sin(theta), "k", lw=0.6)
    for label, p in poles.items():
        p = np.asarray(p, dtype=complex)
        ax.plot(p.real, p.imag, "x", label=label)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _svg(fig)


def search_figure(trace: Sequence[Mapping[str, object]]) -> str:
    """The bandwidth search: each tried ω_n and its certificate margin, passed or not."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.0))
    for passed, marker, label in ((True, "o", "certified"), (False, "x", "not certified")):
        points = [(s["wn"], s["margin"]) for s in trace if bool(s["passed"]) is passed and s.get("margin") is not None]
        if points:
            ax.plot(*zip(*points, strict=True), marker, label=label)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("ω_n tried [rad/s]")
    ax.set_ylabel("certificate margin")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _svg(fig)


def gains_figure(series: Mapping[str, tuple[list, list]], changes: Sequence, drifted: Sequence, title: str) -> str:
    """Gains over time (``{parameter: (times, values)}``), configuration changes as lines, drift flags as rings."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.2))
    for parameter, (times, values) in series.items():
        ax.plot(times, values, "o-", ms=3, label=parameter)
    for when in changes:
        ax.axvline(when, color="tab:gray", ls="--", lw=0.8)
    if drifted:
        times, values = zip(*drifted, strict=True)
        ax.plot(times, values, "o", ms=10, mfc="none", mec="tab:red", label="drift flagged")
    ax.set_yscale("log")
    ax.set_title(title + " (dashed: a configuration change)", fontsize=10)
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3, which="both")
    fig.autofmt_xdate()
    return _svg(fig)


def checks_figure(points: Mapping[str, Sequence[tuple]], tolerance: float, title: str) -> str:
    """Field checks over time: each loop's RMS error from its promise per flight, the tolerance dashed."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 2.6))
    for loop, pts in points.items():
        if pts:
            ax.plot(*zip(*pts, strict=True), "o", label=loop)
    ax.axhline(tolerance, color="tab:red", ls="--", label=f"tolerance {tolerance:.0%}")
    ax.set_ylabel("RMS error per unit step")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.autofmt_xdate()
    return _svg(fig)
