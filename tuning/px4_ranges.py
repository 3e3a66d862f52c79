"""PX4's documented ranges of the gains ddtune writes: ``@min``, ``@max`` and ``@decimal`` of each parameter.

Read from PX4's parameter definitions (``mc_rate_control_params``, ``mc_att_control_params``,
``multicopter_position_control_gain_params``; ``mc_pos_control_params.c`` before v1.11, when the
velocity gains were ``MPC_*_VEL_{P,I,D}`` in normalised thrust per m/s). A bound PX4 leaves open
(``MC_PITCHRATE_I`` has no ``@max``) is None. QGroundControl refuses, or warns about, a value
outside the range, and PX4's own autotuner clamps to it: a tuning that needs one is not a
recommendation for the firmware as documented.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .px4 import parse_version
from .ranges import ParameterRange, Violation

__all__ = ["ParameterRange", "Violation", "parameter_range", "violations"]


def _ranges(*rows: tuple[str, float | None, float | None, int]) -> dict[str, ParameterRange]:
    return {name: ParameterRange(name, low, high, dec, "PX4") for name, low, high, dec in rows}


# (name, @min, @max, @decimal) as PX4's definitions give them
_RATE_AND_ATTITUDE = _ranges(
    ("MC_ROLLRATE_P", 0.01, 0.5, 3),
    ("MC_PITCHRATE_P", 0.01, 0.6, 3),
    ("MC_YAWRATE_P", 0.0, 0.6, 3),
    ("MC_ROLLRATE_I", 0.0, None, 3),
    ("MC_PITCHRATE_I", 0.0, None, 3),
    ("MC_YAWRATE_I", 0.0, None, 3),
    ("MC_ROLLRATE_D", 0.0, 0.01, 4),
    ("MC_PITCHRATE_D", 0.0, None, 4),
    ("MC_YAWRATE_D", 0.0, None, 4),
    ("MC_ROLLRATE_FF", 0.0, None, 4),
    ("MC_PITCHRATE_FF", 0.0, None, 4),
    ("MC_YAWRATE_FF", 0.0, None, 4),
    ("MC_ROLLRATE_K", 0.01, 5.0, 4),
    ("MC_PITCHRATE_K", 0.01, 5.0, 4),
    ("MC_YAWRATE_K", 0.01, 5.0, 4),
    ("MC_ROLL_P", 0.0, 12.0, 2),
    ("MC_PITCH_P", 0.0, 12.0, 2),
    ("MC_YAW_P", 0.0, 5.0, 2),
    ("MPC_XY_P", 0.0, 2.0, 2),
    ("MPC_Z_P", 0.1, 1.5, 2),
)
# v1.11+: velocity gains in m/s² per m/s
_ACCELERATION_UNITS = _ranges(
    ("MPC_XY_VEL_P_ACC", 1.2, 5.0, 2),
    ("MPC_XY_VEL_I_ACC", 0.0, 60.0, 2),
    ("MPC_XY_VEL_D_ACC", 0.1, 2.0, 2),
    ("MPC_Z_VEL_P_ACC", 2.0, 15.0, 2),
    ("MPC_Z_VEL_I_ACC", 0.2, 3.0, 2),
    ("MPC_Z_VEL_D_ACC", 0.0, 2.0, 2),
)
# before v1.11: normalised thrust per m/s
_THRUST_UNITS = _ranges(
    ("MPC_XY_VEL_P", 0.06, 0.15, 2),
    ("MPC_XY_VEL_I", 0.0, 0.1, 3),
    ("MPC_XY_VEL_D", 0.005, 0.1, 3),
)


def parameter_range(name: str, version: str | int | Sequence[int]) -> ParameterRange | None:
    """The documented range of ``name`` on firmware ``version`` (None when ddtune has none for it).

    Examples
    --------
    >>> from tuning import px4_ranges
    >>> px4_ranges.parameter_range("MC_PITCH_P", "v1.15").describe()
    '[0, 12]'
    >>> px4_ranges.parameter_range("MPC_XY_VEL_P", "v1.10").high
    0.15
    """
    table = {**_RATE_AND_ATTITUDE, **(_ACCELERATION_UNITS if parse_version(version) >= (1, 11, 0) else _THRUST_UNITS)}
    return table.get(name)


def violations(parameters: Mapping[str, float], version: str | int | Sequence[int]) -> list[Violation]:
    """Every value in ``parameters`` outside its documented range on ``version``, in the order given.

    Examples
    --------
    >>> from tuning import px4_ranges
    >>> [v.describe() for v in px4_ranges.violations({"MC_PITCH_P": 13.1, "MC_PITCHRATE_P": 0.07}, "v1.15")]
    ["MC_PITCH_P = 13.1 is above PX4's documented range [0, 12]"]
    """
    out = []
    for name, value in parameters.items():
        r = parameter_range(name, version)
        if r is not None and not r.contains(float(value)):
            out.append(Violation(r, float(value)))
    return out
