"""The versioned store: content-addressed objects and Delta Lake tables."""

from terrainlog.store.damage import Fault, StoreDamageError
from terrainlog.store.journal import Transaction
from terrainlog.store.objects import (
    ObjectStore,
    copy_and_hash,
    hash_file,
    stage_copy,
    start_writeback,
    sync_filesystem,
)
from terrainlog.store.store import DEFAULT_STORE, StagedLog, Store
from terrainlog.store.tables import LOGS_SCHEMA, Table

__all__ = [
    "DEFAULT_STORE",
    "LOGS_SCHEMA",
    "Fault",
    "ObjectStore",
    "StagedLog",
    "Store",
    "StoreDamageError",
    "Table",
    "Transaction",
    "copy_and_hash",
    "hash_file",
    "stage_copy",
    "start_writeback",
    "sync_filesystem",
]
