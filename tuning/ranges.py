"""Documented parameter ranges and the values outside them, whichever autopilot documents them."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ParameterRange", "Violation"]


@dataclass(frozen=True)
class ParameterRange:
    """One parameter's documented range: ``low`` ≤ value ≤ ``high`` (None: unbounded), shown to ``decimals``.

    ``autopilot`` names whose documentation the range is (``"PX4"``, ``"ArduPilot"``).

    Examples
    --------
    >>> r = ParameterRange("ATC_RAT_PIT_P", 0.01, 0.5, 3, "ArduPilot")
    >>> r.contains(0.6), r.describe()
    (False, '[0.01, 0.5]')
    """

    name: str
    low: float | None
    high: float | None
    decimals: int
    autopilot: str = "PX4"

    def contains(self, value: float) -> bool:
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)

    def describe(self) -> str:
        low = "−∞" if self.low is None else f"{self.low:g}"
        high = "∞" if self.high is None else f"{self.high:g}"
        return f"[{low}, {high}]"


@dataclass(frozen=True)
class Violation:
    """A value outside its parameter's range."""

    range: ParameterRange
    value: float

    @property
    def above(self) -> bool:
        return self.range.high is not None and self.value > self.range.high

    def describe(self) -> str:
        side = "above" if self.above else "below"
        return (
            f"{self.range.name} = {self.value:.{max(self.range.decimals + 1, 3)}g} is {side} "
            f"{self.range.autopilot}'s documented range {self.range.describe()}"
        )
