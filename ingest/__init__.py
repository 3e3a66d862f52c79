"""Logs -> lake: PX4 ULog readers, the PX4 topic map, canonical channels, the Parquet lake.

``ingest_ulog(path, lake)`` is the entry point; MCAP and mocap CSV readers, time alignment and
dataset extraction come with the rest of the ingestion issue. Ingest never imports ``tuning``.
"""

from .pipeline import IngestResult, ingest_ulog
from .ulog import IngestError

__all__ = ["IngestError", "IngestResult", "ingest_ulog"]
