"""The results store: tuned gains against aircraft configuration over time, on SQLite or PostgreSQL.

``open_engine(url)`` opens (and on first use creates) the store; its URL is resolved by the caller
(``flows.config.Settings``); ``writes`` records logs and runs
idempotently; ``queries`` answers analysts; ``export`` writes QGroundControl parameter files;
``sql`` runs read-only DuckDB SQL over the store and the lake.
"""

from .engine import open_engine
from .migrate import StoreSchemaError

__all__ = ["StoreSchemaError", "open_engine"]
