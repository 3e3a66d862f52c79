"""Exceptions raised by ddtune's numerics for input that cannot be tuned as given."""

__all__ = ["FalsifiedError", "NonMinimumPhaseError", "NotIdentifiableError", "TuningInputError"]


class TuningInputError(ValueError):
    """Input that the method cannot use: the message names the argument and what to change."""


class NotIdentifiableError(TuningInputError):
    """The excitation leaves the regression rank-deficient; ``parameters`` names the culprits."""

    def __init__(self, message: str, parameters: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.parameters = parameters


class NonMinimumPhaseError(TuningInputError):
    """A transfer function that must be inverted has a zero on or outside the unit circle."""

    def __init__(self, message: str, zeros: tuple[complex, ...] = ()) -> None:
        super().__init__(message)
        self.zeros = zeros


class FalsifiedError(TuningInputError):
    """The data falsify every controller the method may return: the reference model must change.

    Raised by :func:`tuning.unfalsify.tune` when even δ = 0 fails the small-gain test
    (thesis Algorithm 4, step 4); ``norm`` is the estimated ‖QΔ_Q‖∞ of that best candidate.
    """

    def __init__(self, message: str, norm: float = float("nan")) -> None:
        super().__init__(message)
        self.norm = norm
