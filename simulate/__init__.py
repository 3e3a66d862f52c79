"""Synthetic PX4 flights from plant models, written as real log formats (filled by the ingestion issue)."""
