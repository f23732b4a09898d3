"""A small in-process cache of response bodies for the hot read-only GETs.

Entries are keyed so that they can never be stale: a demo's JSON by ``(id, created_at, version)`` (the
version is incremented in the same transaction as every change of the demo, its frames or masks -- see
``storage.models``; ``created_at`` tells a re-used id apart), a thumbnail by its content digest. Every
request still reads the current key from the database (one indexed single-row query), so writes by any
process -- API, pool or Celery workers -- are visible immediately; nothing needs explicit invalidation.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass

__all__ = ["Cached", "BodyCache", "etag_of", "etag_matches"]


@dataclass(frozen=True)
class Cached:
    body: bytes
    etag: str  # quoted strong entity tag, e.g. '"3f2a..."'


def etag_of(body: bytes) -> str:
    return '"' + hashlib.sha256(body).hexdigest()[:32] + '"'


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """RFC 9110 ``If-None-Match`` (weak comparison): ``*`` or any listed tag equal to ``etag``."""
    if not if_none_match:
        return False
    if if_none_match.strip() == "*":
        return True
    bare = etag.removeprefix("W/")
    return any(t.strip().removeprefix("W/") == bare for t in if_none_match.split(","))


class BodyCache:
    """A thread-safe LRU of :class:`Cached` bodies bounded by their total size (``max_bytes`` 0: off)."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max(0, int(max_bytes))
        self._items: OrderedDict[Hashable, Cached] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable) -> Cached | None:
        with self._lock:
            item = self._items.get(key)
            if item is None:
                self.misses += 1
                return None
            self._items.move_to_end(key)
            self.hits += 1
            return item

    def put(self, key: Hashable, item: Cached) -> None:
        n = len(item.body)
        if n > self.max_bytes // 8:  # no single entry may take more than an eighth of the cache
            return
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._size -= len(old.body)
            self._items[key] = item
            self._size += n
            while self._size > self.max_bytes:
                _, dropped = self._items.popitem(last=False)
                self._size -= len(dropped.body)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._size = 0

    def __len__(self) -> int:
        return len(self._items)

    @property
    def size_bytes(self) -> int:
        return self._size
