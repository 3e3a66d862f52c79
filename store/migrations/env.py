"""Alembic environment: runs the store's migrations on the connection ddtune hands it."""

from alembic import context

from store.schema import metadata

target_metadata = metadata
connection = context.config.attributes.get("connection")
if connection is None:  # pragma: no cover - ddtune always passes its connection
    raise RuntimeError("ddtune runs its migrations through store.migrate, which provides the connection")
context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True)
with context.begin_transaction():
    context.run_migrations()
