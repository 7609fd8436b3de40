"""Small keyed caches on a mesh (in memory) and on disk (expensive bases)."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

__all__ = ["memo", "disk_cache_dir", "disk_load", "disk_save", "array_key"]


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
    """Save a ``dict`` of arrays atomically (write to a temporary name, then rename)."""
    p = _path(kind, params)
    tmp = p.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, p)
    return p
