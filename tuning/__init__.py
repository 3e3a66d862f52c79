"""ddtune's numerics: data-driven tuning of cascaded PID loops, certified from data, mapped to PX4.

Pure numerics on numpy, scipy and python-control: no files, no database, no orchestration.
VRFT (``vrft``, ``cascade``), correlation-based tuning (``cbt``), controller unfalsification
(``unfalsify``), instruments (``instruments``), identification (``identify``: ARX, OE, PBSID), the
stability gate (``certify``), reference models (``reference``), controller families
(``controllers``), closed-loop simulation (``simulation``), model-based checks (``validate``) and
model-matching refinement on an identified model (``refine``), and PX4's control laws and
parameters (``px4``) with their documented ranges (``px4_ranges``).
"""

from . import (
    cascade,
    cbt,
    certify,
    controllers,
    exceptions,
    identify,
    instruments,
    px4,
    px4_ranges,
    reference,
    refine,
    result,
    simulation,
    unfalsify,
    validate,
    vrft,
)
from .exceptions import FalsifiedError, NonMinimumPhaseError, NotIdentifiableError, TuningInputError

__all__ = [
    "FalsifiedError",
    "NonMinimumPhaseError",
    "NotIdentifiableError",
    "TuningInputError",
    "cascade",
    "cbt",
    "certify",
    "controllers",
    "exceptions",
    "identify",
    "instruments",
    "px4",
    "px4_ranges",
    "reference",
    "refine",
    "result",
    "simulation",
    "unfalsify",
    "validate",
    "vrft",
]
