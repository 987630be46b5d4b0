"""Numba on-disk cache keyed by the whole ``qfwall.material`` package, not one file.

Numba stamps a cached function with the modification time and size of the file that defines
it, and links (or inlines) the code of the jitted functions it calls from other files into
it: editing ``spectral.py`` or ``damage_energy.py`` left ``kernel.update`` loading stale
machine code from the cache until ``kernel.py`` was touched. Numba has no public hook for
dependencies, so this module registers cache locators (the documented-in-source
``numba.core.caching`` classes) that, for files of this package only, replace the stamp by a
SHA-1 of the sources of every module of the package: any edit of any of them recompiles all
of them, the cache location is unchanged. Import it before the first ``@numba.njit(cache=True)``
of a module (each jitted module of the package does). With a numba whose caching internals
differ, :data:`INSTALLED` is False and numba's own per-file stamps apply.
"""

from __future__ import annotations

import functools
import hashlib
import os

PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


@functools.cache
def package_stamp(directory: str = PACKAGE_DIR) -> str:
    """SHA-1 over the names and contents of the ``*.py`` files of ``directory`` (sorted)."""
    h = hashlib.sha1()
    for name in sorted(os.listdir(directory)):
        if name.endswith(".py"):
            h.update(name.encode())
            with open(os.path.join(directory, name), "rb") as f:
                h.update(f.read())
    return h.hexdigest()


def tracked(py_file: str) -> bool:
    """Whether ``py_file`` belongs to this package (its functions get the package stamp)."""
    return os.path.dirname(os.path.abspath(py_file)) == PACKAGE_DIR


def _install() -> bool:
    try:
        from numba.core import caching

        bases = [caching._UserProvidedCacheLocator, caching._InTreeCacheLocator,
                 caching._UserWideCacheLocator]
        registry = caching.CacheImpl._locator_classes
    except AttributeError:  # numba internals changed: keep numba's per-file stamps
        return False
    if any(getattr(c, "_qfwall_package_stamp", False) for c in registry):
        return True
    made = []
    for base in bases:

        def get_source_stamp(self) -> tuple[str, str]:
            return ("qfwall.material", package_stamp())

        def from_function(cls, py_func, py_file, _base=base):
            if not tracked(py_file):
                return None
            return _base.from_function.__func__(cls, py_func, py_file)

        made.append(type("Package" + base.__name__.lstrip("_"), (base,), {
            "_qfwall_package_stamp": True,
            "get_source_stamp": get_source_stamp,
            "from_function": classmethod(from_function),
        }))
    registry[:0] = made
    return True


#: True when the package-wide stamps are in use
INSTALLED = _install()
