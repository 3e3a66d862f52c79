"""ddtune's numerics: data-driven tuning of cascaded PID loops, certified from data, mapped to PX4 and ArduPilot.

Pure numerics on numpy, scipy and python-control: no files, no database, no orchestration.
VRFT (``vrft``, ``cascade``), correlation-based tuning (``cbt``), controller unfalsification
(``unfalsify``), instruments (``instruments``), identification (``identify``: ARX, OE, PBSID), the
stability gate (``certify``) with its per-frequency confidence bounds (``confidence``), the tuned loop
scored against the flown one (``scorecard``), reference models (``reference``), controller families
(``controllers``), closed-loop simulation (``simulation``), model-based checks (``validate``) and
model-matching refinement on an identified model (``refine``), and PX4's control laws and
parameters (``px4``) with their documented ranges (``px4_ranges``) and vehicle types
(``px4_vehicle``), ArduCopter's (``ardupilot``), and the one cascade policy (``cascade_policy``)
with each autopilot's side of it (``px4_cascade``, ``ardupilot_cascade``).
"""

from importlib import import_module

from .exceptions import FalsifiedError, NonMinimumPhaseError, NotIdentifiableError, TuningInputError

# Submodules load on first use (PEP 562): python-control and scipy cost a command that only needs
# px4_vehicle or px4_ranges about two seconds; ``from tuning import cascade`` works as before.
_SUBMODULES = frozenset(
    {
        "ardupilot", "ardupilot_cascade", "cascade", "cascade_policy", "cbt", "certify", "confidence", "controllers",
        "exceptions", "identify", "instruments", "px4", "px4_ranges", "px4_vehicle", "ranges", "reference", "refine",
        "result", "scorecard", "simulation", "unfalsify", "validate", "vrft",
    }
)  # fmt: skip


def __getattr__(name: str):
    if name in _SUBMODULES:
        return import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _SUBMODULES)


__all__ = [
    "FalsifiedError",
    "NonMinimumPhaseError",
    "NotIdentifiableError",
    "TuningInputError",
    "cascade",
    "cbt",
    "certify",
    "confidence",
    "controllers",
    "exceptions",
    "identify",
    "instruments",
    "px4",
    "px4_ranges",
    "px4_vehicle",
    "reference",
    "refine",
    "result",
    "scorecard",
    "simulation",
    "unfalsify",
    "validate",
    "vrft",
]
