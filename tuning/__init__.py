"""ddtune's numerics: data-driven tuning of cascaded PID loops (VRFT, instruments, PX4 mapping).

Pure numerics on numpy, scipy and python-control: no files, no database, no orchestration.
"""

from . import cascade, controllers, exceptions, identify, px4, reference, validate, vrft
from .exceptions import NonMinimumPhaseError, NotIdentifiableError, TuningInputError

__all__ = [
    "NonMinimumPhaseError",
    "NotIdentifiableError",
    "TuningInputError",
    "cascade",
    "controllers",
    "exceptions",
    "identify",
    "px4",
    "reference",
    "validate",
    "vrft",
]
