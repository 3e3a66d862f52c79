"""Logs -> lake: PX4 ULog readers, the PX4 topic map, canonical channels, the Parquet lake.

``ingest_file(path, lake)`` ingests any log by its suffix and ``discover(paths)`` finds them;
``ingest_ulog(path, lake)`` is the entry point for flight logs (read by ``ulog_decode``, ddtune's
own decoder, or by pyulog, which it equals: ``ulog.read_ulog``); ``pipeline.ingest_mcap`` and
``pipeline.ingest_mocap_csv`` (Motive, Vicon Nexus) for mocap, ``pairing.pair_mocap`` aligns a mocap
log to a flight log, ``datasets.extract`` makes a tuning dataset. Ingest never imports ``tuning``.
"""

from .discover import discover, ingest_file
from .pipeline import IngestResult, ingest_ulog
from .ulog import IngestError

__all__ = ["IngestError", "IngestResult", "discover", "ingest_file", "ingest_ulog"]
