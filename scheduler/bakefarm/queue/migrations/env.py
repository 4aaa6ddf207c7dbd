"""Alembic environment: run by bakefarm.queue.db.migrate with a live connection."""

from alembic import context

from bakefarm.queue.models import Base

config = context.config
connection = config.attributes.get("connection")
if connection is None:  # pragma: no cover - the farm always passes a connection
    raise RuntimeError("run migrations through bakefarm.queue.db.migrate")

context.configure(connection=connection, target_metadata=Base.metadata,
                  render_as_batch=connection.dialect.name == "sqlite")
with context.begin_transaction():
    context.run_migrations()
