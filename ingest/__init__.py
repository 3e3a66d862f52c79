"""Logs -> lake: PX4 ULog readers, the PX4 topic map, canonical channels, the Parquet lake.

``ingest_ulog(path, lake)`` is the entry point for flight logs; ``pipeline.ingest_mcap`` and
``pipeline.ingest_mocap_csv`` (Motive, Vicon Nexus) for mocap, ``pairing.pair_mocap`` aligns a mocap
log to a flight log, ``datasets.extract`` makes a tuning dataset. Ingest never imports ``tuning``.
"""

from .pipeline import IngestResult, ingest_ulog
from .ulog import IngestError

__all__ = ["IngestError", "IngestResult", "ingest_ulog"]
