"""The result every tuning method returns: gains, criterion, warnings and the stability certificate."""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np

from .certify import Certificate
from .controllers import ControllerFamily

__all__ = ["TuningResult"]


@dataclass(frozen=True, eq=False)
class TuningResult:
    """Outcome of :func:`tuning.vrft.tune`, :func:`tuning.cbt.tune` and :func:`tuning.unfalsify.tune`.

    Attributes
    ----------
    theta : ndarray
        Estimated parameters, ordered as ``family.names``.
    gains : dict
        ``{name: value}``: ``kp, ki, kd, kff`` for PID-type families, ``theta0``… for linear ones.
    cost : float
        The method's criterion at the estimate: VRFT's (1/N)Σ(u_L − φ_Lᵀθ̂)², CbT's fᵀf,
        unfalsification's (1 − δ)J_n + δJ_v per sample.
    controller : control.TransferFunction
        C(z) on the error for SISO families; [C_r(z), −C_y(z)] on [r; y] for two-input ones.
    warnings : list of str
        Things a control engineer should know about this estimate.
    family : ControllerFamily
        The family tuned.
    n_samples : int
        Samples used.
    method : str
        How the estimate was formed (``"least squares"``, the instrument, ``"CbT, l=52"``, …).
    certificate : Certificate or None
        The data-driven stability test (:mod:`tuning.certify`); None only when it was not asked for.
    """

    theta: np.ndarray
    gains: dict[str, float]
    cost: float
    controller: control.TransferFunction
    warnings: list[str] = field(default_factory=list)
    family: ControllerFamily | None = None
    n_samples: int = 0
    method: str = "least squares"
    certificate: Certificate | None = None

    @property
    def status(self) -> str:
        """``"recommended"``, ``"rejected"``, ``"uncertified"`` or ``"comparison only"``.

        Rejected: the certificate failed. Uncertified: no certificate, or one the data could not
        decide. Comparison only: certified, but the structure is not one stock PX4 can fly (a SISO
        PID with D on the error, a generic linear family), so it is never exported as PX4
        parameters. Recommended: everything else.
        """
        c = self.certificate
        if c is None or c.status == "uncertified":
            return "uncertified"
        if c.status == "fail":
            return "rejected"
        if self.family is not None and not self.family.autopilot_law:
            return "comparison only"
        return "recommended"
