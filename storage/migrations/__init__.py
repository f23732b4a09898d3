"""Alembic migrations of the DITTO Studio database (applied by ``storage.db.migrate``)."""
