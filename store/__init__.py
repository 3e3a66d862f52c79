"""The results store: schema, migrations, writes, analyst queries (filled by the store issue)."""
