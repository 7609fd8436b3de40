"""Small keyed caches on a mesh (in memory) and on disk (expensive bases).

The disk cache is shared by every process of the machine (sweep workers included): a
file appears whole or not at all (written under a temporary name, then renamed), and
:func:`disk_cached` builds an entry under a lock so that two processes wanting the same
basis build it once, the second loading what the first saved.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import threading
from pathlib import Path

import numpy as np

__all__ = ["memo", "disk_cache_dir", "disk_load", "disk_save", "disk_lock", "disk_cached", "array_key"]


def array_key(*arrays) -> str:
    """A short hash of arrays' contents (dtype, shape and bytes)."""
    h = hashlib.sha1()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:20]


def memo(mesh, key, make, limit: int = 8):
    """Return ``mesh.cache[key]``, building it with ``make()`` on a miss. At most
    ``limit`` entries of the same kind (``key[0]``) are kept, oldest dropped first, so
    that editing sessions that try many handle sets stay bounded in memory."""
    cache = mesh.cache
    if key in cache:
        value = cache.pop(key)
        cache[key] = value  # most recently used last
        return value
    same = [k for k in cache if isinstance(k, tuple) and k[:1] == key[:1]]
    for k in same[: max(0, len(same) - limit + 1)]:
        del cache[k]
    value = make()
    cache[key] = value
    return value


def disk_cache_dir() -> Path:
    """``$ARAP_GLE_CACHE`` or ``~/.cache/arap-gle``; created on demand."""
    root = os.environ.get("ARAP_GLE_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "arap-gle")
    p = Path(root)
    p.mkdir(parents=True, exist_ok=True)
    return p


def _path(kind: str, params: dict) -> Path:
    tag = hashlib.sha1(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:24]
    return disk_cache_dir() / f"{kind}-{tag}.npz"


def disk_load(kind: str, params: dict):
    """Load a cached ``dict`` of arrays or return ``None``. A corrupt file is ignored."""
    p = _path(kind, params)
    if not p.exists():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception:
        return None


def disk_save(kind: str, params: dict, arrays: dict) -> Path:
    """Save a ``dict`` of arrays atomically: written to a temporary file of a unique name
    (per process and thread) in the cache folder, then renamed over the entry, so that a
    reader or a concurrent writer never sees a partial file."""
    p = _path(kind, params)
    tmp = p.with_name(f"{p.stem}.{os.getpid()}.{threading.get_ident()}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return p


@contextlib.contextmanager
def disk_lock(kind: str, params: dict):
    """Hold an exclusive lock on the cache entry ``(kind, params)`` (other processes
    wait). ``flock`` on ``<entry>.lock``: the kernel releases it when its holder exits or
    is killed, so a crashed builder leaves no stale lock; the small lock file stays
    (removing it could let a third process lock a new file while a second holds the old).
    Without ``fcntl`` (Windows) nothing is locked and concurrent builders only duplicate
    work (saving stays atomic)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    lock = _path(kind, params).with_suffix(".lock")
    fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def disk_cached(kind: str, params: dict, build, valid=None) -> dict:
    """The cached ``dict`` of arrays ``(kind, params)``, built with ``build()`` and saved
    on a miss. ``valid(arrays) -> bool`` rejects an entry that does not fit (it is then
    rebuilt). Building happens under :func:`disk_lock`: a process that waited for another
    one's build loads its result instead of building again.

    Examples
    --------
    >>> import numpy as np
    >>> calls = []
    >>> def build():
    ...     calls.append(1)
    ...     return {"x": np.arange(3)}
    >>> key = {"doctest": "disk_cached", "nonce": float(np.random.default_rng().random())}
    >>> a = disk_cached("doctest", key, build); b = disk_cached("doctest", key, build)
    >>> len(calls), b["x"].tolist()
    (1, [0, 1, 2])
    >>> _path("doctest", key).unlink(); _path("doctest", key).with_suffix(".lock").unlink()
    """
    def ok(hit):
        return hit is not None and (valid is None or valid(hit))

    hit = disk_load(kind, params)
    if ok(hit):
        return hit
    with disk_lock(kind, params):
        hit = disk_load(kind, params)  # built by another process while this one waited
        if ok(hit):
            return hit
        arrays = build()
        disk_save(kind, params, arrays)
        return arrays
