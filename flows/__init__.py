"""Prefect flows and deployments wiring ingest, tuning and store; the ``ddtune`` CLI (flows issue)."""
