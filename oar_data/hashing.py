"""The one content hash of oar: 16 hex digits of the sha256 of an object's canonical JSON (sorted keys).

Config hashes (a shard folder's, an experiment run's) are this digest of the options that change what they hold,
so the same options hash the same on any machine and in any key order."""
from __future__ import annotations

import hashlib
import json


def digest(obj) -> str:
    """``obj``: JSON-serialisable (dicts, lists, strings, numbers, booleans, None)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]
