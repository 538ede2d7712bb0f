"""Where numba keeps the compiled kernels between processes (issue 14).

Every kernel is ``@njit(cache=True)``. numba looks for a writable cache directory in this
order: ``NUMBA_CACHE_DIR`` if set (an unwritable one is skipped), the ``__pycache__`` beside
the source file (the editable install's ``src/micronav/*/__pycache__``, or site-packages in
a virtual environment), then the user-wide ``~/.cache/numba`` (``$XDG_CACHE_HOME``). Where
none is writable (a read-only installation with no writable home, as in some containers)
numba refuses to decorate a cached function and the import fails.
:func:`ensure_writable_cache`, called by ``micronav/__init__.py`` before any kernel is
defined, then points ``NUMBA_CACHE_DIR`` at a per-user directory under the system temp
directory: the first run compiles, later runs load from there. It imports nothing heavy
(``micronav --help`` stays instant): two ``access`` calls.
"""

from __future__ import annotations

import os
import sys


def writable_dir(path: str) -> bool:
    """True if ``path`` exists or can be made and is writable (``os.access``: permissions and
    read-only mounts; numba itself tries a temporary file, which costs tempfile's import)."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def ensure_writable_cache(package_dir: str | None = None, environ=os.environ, writable=writable_dir) -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to a temporary per-user directory when neither the package's
    ``__pycache__`` nor the user-wide cache is writable and the user set none; returns the
    directory set, or None when numba's own choice stands. ``environ`` (a mapping) and
    ``writable`` (a predicate on a directory path) are the process's unless given (tests)."""
    if environ.get("NUMBA_CACHE_DIR"):
        return None
    package_dir = os.fspath(package_dir) if package_dir is not None else os.path.dirname(os.path.abspath(__file__))
    if writable(os.path.join(package_dir, "__pycache__")):
        return None
    home_cache = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    if not home_cache.startswith("~") and writable(os.path.join(home_cache, "numba")):
        return None
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else "user"
    fallback = os.path.join(tempfile.gettempdir(), f"micronav-numba-cache-{uid}")
    environ["NUMBA_CACHE_DIR"] = fallback
    if "numba" in sys.modules:  # numba read its configuration already
        sys.modules["numba"].config.CACHE_DIR = fallback
    return fallback
