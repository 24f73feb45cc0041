"""The catalog's Alembic migrations: ``versions/`` from the first schema (0001, what the
catalog was before it was versioned) to the head. :func:`bench.catalog.store.Catalog` runs
them on open; a catalog with tables but no version is the first schema, stamped 0001."""
