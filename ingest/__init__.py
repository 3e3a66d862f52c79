"""Logs -> lake: readers, the PX4 topic map, canonical channels (filled by the ingestion issue)."""
