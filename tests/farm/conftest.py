"""Farm test fixtures (defined in farmkit.py): db_url runs a test on SQLite and on PostgreSQL."""

from farmkit import db_url, farm, postgres, start_farm, zone  # noqa: F401
