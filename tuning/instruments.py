"""Instrumental variables for VRFT: noise-free copies of the output that the regressors are filtered from.

Each instrument's ``output(u, y, Ts)`` returns (ŷ, warnings): a signal that follows the
noise-free output y but is uncorrelated with y's measurement noise; VRFT filters it exactly as
it filters y to build ζ. ``u`` is the recorded plant input.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import control
import numpy as np

from . import identify, px4, simulation
from ._lti import as_poly, check_signals, integrates, lfilter
from ._memo import Memo, forget_all, record_key
from .controllers import ControllerFamily
from .exceptions import NotIdentifiableError, TuningInputError

__all__ = [
    "ARX",
    "OE",
    "ClosedLoop",
    "Instrument",
    "Repeated",
    "SimulatedOutput",
    "forget_fits",
]


@dataclass(frozen=True, eq=False)
class Repeated:
    """Instrument from a repeated experiment: the output ``y2`` of a second run with the same u."""

    y2: np.ndarray

    def output(self, u: np.ndarray, y: np.ndarray, Ts: float) -> tuple[np.ndarray, list[str]]:
        """The noise-independent copy of y from which the instrument is filtered."""
        y2 = check_signals(y=y, y2=self.y2)["y2"]
        return y2, []

    def describe(self) -> str:
        return "repeated experiment"


@dataclass(frozen=True)
class ARX:
    """Instrument from an ARX(na, nb, nk) plant model identified on the same data (thesis Alg. 1).

    ŷ = P̂(z)·u is the model's simulated output; in open loop u is exogenous, so ŷ does not
    correlate with the measurement noise (in closed loop it does: use :class:`ClosedLoop`).
    ``nk=None`` estimates the delay (:func:`tuning.identify.estimate_delay`). ``ARX(5, 5, nk)`` is
    the thesis's choice.
    """

    na: int = 5
    nb: int = 5
    nk: int | None = None

    def output(self, u: np.ndarray, y: np.ndarray, Ts: float) -> tuple[np.ndarray, list[str]]:
        """Identify P̂ from (u, y) and return its simulated output, with fit warnings."""
        nk = self.nk if self.nk is not None else identify.estimate_delay(u, y, self.na, self.nb)
        with _explained(f"ARX({self.na},{self.nb},{nk})"):
            model = identify.arx(u, y, self.na, self.nb, nk, Ts)
        return lfilter(as_poly(model), u), _fit_notes(model)

    def describe(self) -> str:
        return f"ARX({self.na},{self.nb},{'auto' if self.nk is None else self.nk})"


@dataclass(frozen=True)
class OE:
    """Instrument from an output-error model OE(nb, nf, nk) fitted by Steiglitz–McBride.

    Same role as :class:`ARX`, but the plant model is consistent under white output noise, where
    an ARX fit is biased; when the controller class cannot match M exactly, the VRFT-IV estimate
    depends on how close ŷ is to the noise-free output, so a better model gives a better tuning
    (benchmarks/README.md). ``integrators`` known pure integrators between u and y (1 for an
    attitude or position loop's y_o) are taken out by summing the input, so that the output noise
    stays white (:func:`tuning.identify.oe`), and put back in the model.
    """

    nb: int = 5
    nf: int = 5
    nk: int | None = None
    integrators: int = 0

    def fit(self, u: np.ndarray, y: np.ndarray, Ts: float) -> identify.IdentifiedModel:
        """The OE model of (u, y) that the instrument simulates (nk estimated when None).

        The same record fitted again returns the model already fitted: a bandwidth search tunes
        one dataset for ten reference models, and the plant model does not depend on them.
        """
        key = (self, record_key(u, y, Ts=float(Ts)))
        return _FITTED.get_or_make(key, lambda: self._fit(u, y, Ts))

    def _fit(self, u: np.ndarray, y: np.ndarray, Ts: float) -> identify.IdentifiedModel:
        nk = self.nk
        if nk is None:
            yd = y
            for _ in range(self.integrators):
                yd = np.concatenate([[0.0], np.diff(yd)])
            nk = identify.estimate_delay(u, yd, self.nf, self.nb, output_error=not self.integrators)
        with _explained(self.describe()):
            return identify.oe(u, y, self.nb, self.nf, nk, Ts, integrators=self.integrators)

    def output(
        self, u: np.ndarray, y: np.ndarray, Ts: float, model: identify.IdentifiedModel | None = None
    ) -> tuple[np.ndarray, list[str]]:
        """The OE model's simulated output (``model``: one :meth:`fit` already made), with fit warnings."""
        model = self.fit(u, y, Ts) if model is None else model
        return lfilter(as_poly(model), u), _fit_notes(model)

    @property
    def is_plant_model(self) -> bool:
        """True when the fitted model is the plant u → y itself (no integrators added), fit for a certificate."""
        return self.integrators == 0

    def describe(self) -> str:
        tail = f", {self.integrators} integrator(s)" if self.integrators else ""
        return f"OE({self.nb},{self.nf},{'auto' if self.nk is None else self.nk}{tail})"


# the last few OE fits, by instrument, sample time and the record's bytes (oldest dropped first)
_FITTED = Memo(8)


def forget_fits() -> None:
    """Drop the identified models :meth:`OE.fit` and :func:`identify.pbsid` keep (a benchmark timing
    one identification per tune calls it)."""
    forget_all()


@contextmanager
def _explained(structure: str):
    """Re-raise an identification failure with what usually causes it for an instrument model."""
    try:
        yield
    except NotIdentifiableError as exc:
        raise NotIdentifiableError(
            f"the {structure} instrument model cannot be identified: {exc}",
            exc.parameters,
        ) from exc


def _fit_notes(model: identify.IdentifiedModel) -> list[str]:
    notes = [f"instrument model: {w}" for w in model.warnings]
    if model.fit.fit_percent < 50.0:
        notes.append(
            f"{model.structure} instrument model fits only {model.fit.fit_percent:.1f}% of y: the instrument "
            "is weakly correlated with the regressor and the estimate will be noisy"
        )
    return notes


@dataclass(frozen=True, eq=False)
class SimulatedOutput:
    """Instrument from a noise-free simulated output ``y_hat`` supplied by the caller."""

    y_hat: np.ndarray

    def output(self, u: np.ndarray, y: np.ndarray, Ts: float) -> tuple[np.ndarray, list[str]]:
        """The caller's simulated output, checked against y."""
        return check_signals(y=y, y_hat=self.y_hat)["y_hat"], []

    def describe(self) -> str:
        return "simulated output"


Controller = tuple[ControllerFamily, Sequence[float]]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Instrument for data recorded in closed loop (thesis section 4.1, (4.4)–(4.5), Algorithm 5).

    In closed loop the plant input carries the measurement noise fed back by C_d, so an
    instrument simulated from the recorded u (:class:`ARX`, thesis Algorithm 1) correlates with
    the noise and the estimate stays biased. This one is driven by the injected excitation ū
    only: ``form="closed"`` (4.5) simulates the identified plant P̂ in closed loop with C_d,
    ŷ = P̂/(1 + C_d·P̂)·ū; ``form="open"`` (4.4) simulates ŷ = P̂·ū and needs no C_d.

    ``where="input"`` is the thesis's experiment (ū added to the controller's output, figure
    4.1); ``where="reference"`` is PX4's autotuner's (ū added to the rate setpoint), simulated as
    C_d's reference input — only the closed form applies there. In a cascade
    (:func:`tuning.cascade.tune`) both loops' instruments come from the same simulation driven by
    ū, never from r̄_i or the closed-loop u.

    Parameters
    ----------
    excitation : array_like
        ū, the injected excitation (recorded, or recovered with
        :func:`tuning.px4.reconstruct_excitation`).
    stabilising_controller : (ControllerFamily, theta) or ((family_i, theta_i), (family_o, theta_o))
        C_d during the experiment: a family from :mod:`tuning.controllers` with its parameter
        vector (e.g. ``(controllers.px4_rate(Ts), [kp, ki, kd])`` from the log's PX4 gains via
        :func:`tuning.px4.gains_from_parameters`); a pair of them when both cascade loops were
        closed. None only with ``form="open"``.
    plant_model : control.TransferFunction or (TF, TF), optional
        P̂ (u → y), or (u → y_i, u → y_o) for a cascade. None: identified from the recorded
        (u, y) with :func:`tuning.identify.pbsid` — order ``order``; in a cascade u → y_i, with
        u → y_o the same model followed by Ts/(z − 1) once the data confirm that y_o integrates
        y_i (else a joint u → (y_i, y_o) model of order ``order + 1``), windows
        ``past``/``future``, known input ``delay``. The thesis used order 3, p = f = 40, delay 5.
    where : {"input", "reference"}
    form : {"closed", "open"}
    identification : {"pbsid", "sweep"}
        How P̂ is identified when not given: PBSID (the thesis's, for broadband excitation: PRBS,
        steps) or, for a frequency sweep (ArduPilot's SYSTEMID chirp, on which PBSID's past
        window is ill-conditioned), the excitation's cross-spectral ratio fitted in the
        frequency domain (:func:`tuning.frf.sweep_model`).
    """

    excitation: np.ndarray
    stabilising_controller: Controller | tuple[Controller, Controller] | None = None
    plant_model: control.TransferFunction | tuple[control.TransferFunction, control.TransferFunction] | None = None
    where: str = "input"
    form: str = "closed"
    order: int = 3
    past: int = 40
    future: int | None = None
    delay: int = 0
    identification: str = "pbsid"

    def __post_init__(self) -> None:
        if self.identification not in ("pbsid", "sweep"):
            raise TuningInputError(f"identification must be 'pbsid' or 'sweep', got {self.identification!r}")
        if self.where not in ("input", "reference"):
            raise TuningInputError(f"where must be 'input' or 'reference', got {self.where!r}")
        if self.form not in ("closed", "open"):
            raise TuningInputError(f"form must be 'closed' or 'open', got {self.form!r}")
        if self.form == "open" and self.where == "reference":
            raise TuningInputError(
                "form='open' (thesis (4.4)) simulates P̂·ū with ū a plant input; an excitation at the "
                "reference only reaches the plant through C_d: use form='closed'"
            )
        if self.form == "closed" and self.stabilising_controller is None:
            raise TuningInputError("form='closed' (thesis (4.5)) needs the stabilising controller C_d")

    def output(self, u: np.ndarray, y: np.ndarray, Ts: float) -> tuple[np.ndarray, list[str]]:
        """ŷ for one loop: the model's response to ū alone."""
        inner, outer = self._controllers()
        if outer is not None:
            raise TuningInputError(
                "this ClosedLoop instrument describes a closed cascade: tune it with cascade.tune, "
                "which needs both outputs"
            )
        sig = check_signals(u=u, y=y, excitation=self.excitation)
        notes: list[str] = []
        plant = self.plant_model if self.plant_model is not None else self._identify(sig["u"], sig["y"], Ts, notes)
        return self._simulate(plant, None, inner, None, sig["excitation"])[0], notes

    def cascade_outputs(
        self, u: np.ndarray, y_inner: np.ndarray, y_outer: np.ndarray, Ts: float
    ) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """(ŷ_i, ŷ_o) for a cascade: both outputs' responses to ū alone."""
        inner, outer = self._controllers()
        sig = check_signals(u=u, y_inner=y_inner, y_outer=y_outer, excitation=self.excitation)
        if self.plant_model is not None:
            if not (isinstance(self.plant_model, tuple) and len(self.plant_model) == 2):
                raise TuningInputError("a cascade's plant_model is a pair (u → y_inner, u → y_outer)")
            P_i, P_o = self.plant_model
        notes: list[str] = []
        if self.plant_model is None:
            P_i, P_o = self._identify_cascade(sig["u"], sig["y_inner"], sig["y_outer"], Ts, notes)
        y_i, y_o = self._simulate(P_i, P_o, inner, outer, sig["excitation"])
        return y_i, y_o, notes

    def describe(self) -> str:
        if self.plant_model is not None:
            model = "given model"
        elif self.identification == "sweep":
            model = "sweep FRF fit"
        else:
            model = f"PBSID({self.order}, p={self.past})"
        return f"closed-loop ({self.form} form, excitation at the {self.where}, {model})"

    def _controllers(self) -> tuple[Controller | None, Controller | None]:
        c = self.stabilising_controller
        if c is None:
            return None, None
        if len(c) == 2 and isinstance(c[0], ControllerFamily):
            return c, None  # type: ignore[return-value]
        if len(c) == 2 and all(isinstance(x, tuple) and isinstance(x[0], ControllerFamily) for x in c):
            return c[0], c[1]  # type: ignore[return-value]
        raise TuningInputError(
            "stabilising_controller is (family, theta), or ((inner_family, theta_i), (outer_family, theta_o))"
        )

    def _identify_cascade(self, u: np.ndarray, y_inner: np.ndarray, y_outer: np.ndarray, Ts: float, notes: list[str]):
        """(u → y_i, u → y_o): the inner model composed with the integrator the data confirm.

        A joint u → (y_i, y_o) model is avoided where it can be: an estimator's angle integrates
        the measured rate, so its past window is collinear with the rate's and adds nothing.
        """
        confirmed, figures = integrates(y_inner, y_outer, Ts)
        if confirmed:
            P_i = self._identify(u, y_inner, Ts, notes)
            return P_i, P_i * px4.integrator(Ts)
        notes.append(f"y_o is not the integral of y_i ({figures}): u → (y_i, y_o) identified jointly")
        return self._identify(u, np.column_stack([y_inner, y_outer]), Ts, notes, extra=1)

    def _identify(self, u: np.ndarray, y: np.ndarray, Ts: float, notes: list[str], extra: int = 0):
        if self.identification == "sweep" and y.ndim == 1:
            from . import frf

            model = frf.sweep_model(self.excitation, u, y, Ts)
            notes.append(f"closed-loop instrument model: {model.structure}")
            return model
        try:
            model = identify.pbsid(u, y, self.order + extra, self.past, self.future, self.delay, Ts=Ts)
        except NotIdentifiableError as exc:
            raise NotIdentifiableError(
                f"the PBSID plant model for the closed-loop instrument cannot be identified: {exc}",
                exc.parameters,
            ) from exc
        notes.extend(f"closed-loop instrument model: {w}" for w in model.warnings)
        if y.ndim == 1:
            return model.tf()
        return model.tf(output=0), model.tf(output=1)

    def _simulate(self, P_i, P_o, inner, outer, excitation: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        if self.form == "open":
            y_i = lfilter(as_poly(P_i, "plant_model"), excitation)
            return y_i, (lfilter(as_poly(P_o, "plant_model"), excitation) if P_o is not None else None)
        if P_o is None or outer is not None:
            exp = simulation.closed_loop_experiment(
                P_i, inner, excitation, where=self.where, outer_plant=P_o, outer=outer, outer_input="u"
            )
            return exp.y_inner, exp.y_outer
        # cascade data with only the inner loop closed: y_o follows the closed inner loop's u
        exp = simulation.closed_loop_experiment(P_i, inner, excitation, where=self.where)
        return exp.y_inner, lfilter(as_poly(P_o, "plant_model"), exp.u)


Instrument = Repeated | ARX | OE | SimulatedOutput | ClosedLoop
