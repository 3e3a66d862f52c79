"""HTML reports a control engineer reads: one tuning run in full, and a fleet's gains over time.

Self-contained files (inline SVG from matplotlib, no network). The numbers come from the store
(``store.queries``), the signals from the lake (``ingest.datasets``), the models from the run's
artefacts (``tuning.px4_cascade``'s documents).
"""

from .fleet_report import fleet_report
from .run_report import run_report

__all__ = ["fleet_report", "run_report"]
