"""Persistence of DITTO Studio: ORM models, the database engine/sessions and the blob store."""

from storage.blobs import BlobNotFound, BlobStore, ChecksumMismatch
from storage.db import Database, make_engine, migrate

__all__ = ["BlobStore", "BlobNotFound", "ChecksumMismatch", "Database", "make_engine", "migrate"]
