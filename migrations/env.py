"""Alembic environment: runs on the connection ``co2ta migrate`` hands over, or on the configured URL."""

from __future__ import annotations

from alembic import context

from app.config import Settings
from app.db.models import ONLY_ON, Base
from app.db.session import make_engine

config = context.config


def run_migrations(connection) -> None:
    def on_this_database(item, _name, _kind, reflected, _compare_to) -> bool:
        """Whether the schema comparison (``alembic check``) expects ``item`` on this database."""
        only_on = None if reflected else item.info.get(ONLY_ON)
        return only_on is None or only_on == connection.dialect.name

    context.configure(
        connection=connection,
        target_metadata=Base.metadata,
        render_as_batch=True,
        include_object=on_this_database,
    )
    with context.begin_transaction():
        context.run_migrations()


connection = config.attributes.get("connection")
if connection is not None:
    run_migrations(connection)
else:
    url = config.get_main_option("sqlalchemy.url") or Settings().resolved_database_url
    engine = make_engine(url)
    with engine.begin() as own_connection:
        run_migrations(own_connection)
    engine.dispose()
