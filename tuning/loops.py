"""The loop pairs of a multirotor cascade: one table every stage reads (spec, datasets, tuning, flows).

A loop pair is an inner loop and the outer loop closed around it, tuned together from one
experiment (thesis Algorithm 2): the rate and attitude loops of an axis, or the velocity and
position loops of a direction.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ATTITUDE_PAIRS", "LOOP_PAIRS", "POSITION_PAIRS", "TUNED", "LoopPair", "loop_pair"]


@dataclass(frozen=True)
class LoopPair:
    """One loop pair.

    Attributes
    ----------
    name : str
        The pair's name, its outer loop's (``"pitch-attitude"``).
    axis : str
        ``roll``, ``pitch``, ``yaw`` (attitude) or ``x``, ``y``, ``z`` (position).
    inner, outer : str
        The loops' names as :mod:`tuning.px4` maps them to parameters (``"pitch-rate"``).
    family : {"attitude", "position"}
        Which cascade: rate → attitude, or velocity → position.
    not_tuned : str or None
        Why ddtune does not tune this pair yet (None: it does).
    """

    name: str
    axis: str
    inner: str
    outer: str
    family: str
    not_tuned: str | None = None

    @property
    def tuned(self) -> bool:
        return self.not_tuned is None


LOOP_PAIRS: dict[str, LoopPair] = {
    p.name: p
    for p in (
        *(LoopPair(f"{a}-attitude", a, f"{a}-rate", f"{a}-attitude", "attitude") for a in ("roll", "pitch", "yaw")),
        *(LoopPair(f"{a}-position", a, f"{a}-velocity", f"{a}-position", "position") for a in ("x", "y")),
        LoopPair(
            "z-position",
            "z",
            "z-velocity",
            "z-position",
            "position",
            not_tuned="the vertical pair (thrust → vertical velocity → height) is not tuned yet: its plant is the "
            "hover thrust model, not the tilt model of x-position and y-position",
        ),
    )
}
TUNED = tuple(name for name, p in LOOP_PAIRS.items() if p.tuned)
ATTITUDE_PAIRS = tuple(name for name in TUNED if LOOP_PAIRS[name].family == "attitude")
POSITION_PAIRS = tuple(name for name in TUNED if LOOP_PAIRS[name].family == "position")


def loop_pair(name: str) -> LoopPair:
    """The pair called ``name``; an unknown name is a ValueError listing the known ones.

    Examples
    --------
    >>> from tuning.loops import loop_pair
    >>> p = loop_pair("pitch-attitude")
    >>> p.inner, p.family, p.tuned
    ('pitch-rate', 'attitude', True)
    >>> loop_pair("z-position").tuned
    False
    """
    try:
        return LOOP_PAIRS[name]
    except KeyError:
        raise ValueError(f"unknown loop pair {name!r}; expected one of {', '.join(LOOP_PAIRS)}") from None
