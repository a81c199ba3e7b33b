"""Numba's on-disk cache (cache=True), invalidated by the modules a function compiles in.

Numba keys a cached function on its own source file only. A function that calls a compiled
function of another module, or freezes one of its constants, would load machine code from
before an edit of that module: on 22 Dec a new column of sim.kernel's world moved the push
effects that the compiled lockstep's cached step read, and a resumed run trained other bits.
`invalidate_stale` flushes the cache of such a module's functions whenever the sources they
depend on differ from those of the stamp it keeps beside the cache.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import ModuleType

from numba.core.registry import CPUDispatcher


def invalidate_stale(namespace: dict, depends_on: list[ModuleType]) -> None:
    """Flush the cache of every cached compiled function defined in `namespace` (a module's
    globals()) unless the sources of its module and of `depends_on` (every module it compiles
    in, transitively) are those it was cached with. An unwritable cache is left to Numba, which
    then compiles in memory."""
    module = namespace["__name__"]
    sources = [Path(namespace["__file__"])] + [Path(m.__file__) for m in depends_on]
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()
    for name, value in namespace.items():
        if not (isinstance(value, CPUDispatcher) and value.__module__ == module and value._cache.cache_path):
            continue
        stamp = Path(value._cache.cache_path) / f"{module}.{name}.sources"  # _cache: no public hook
        try:
            if stamp.is_file() and stamp.read_text() == digest:
                continue
            value._cache.flush()  # an empty index: the next call compiles and saves anew
            stamp.write_text(digest)
        except OSError:
            continue
