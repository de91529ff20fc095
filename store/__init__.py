"""Recording (MCAP), record schemas, SQLite index and integrity of trials."""
