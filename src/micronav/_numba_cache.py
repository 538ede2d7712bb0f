"""Where numba keeps the compiled kernels between processes (docs/performance.md, numba's caches and the first run).

Every kernel is ``@njit(cache=True)``. numba's own cache is keyed by each function's source
file, so a kernel that calls a kernel of *another* module (the main filter's loop calls the
measurement rows, the session kernels call core's geodesy) is loaded from the cache after
that other module changed: stale machine code, silently (numba issue 6845; it bit this
project once, a filter change that seemed to do nothing: docs/performance.md). :func:`configure_cache`
therefore points ``NUMBA_CACHE_DIR`` at a directory named by a hash of the source of every
module that holds a kernel: an edit to any kernel gives a fresh cache (the next run compiles
what it calls, about two minutes for everything), an edit anywhere else keeps it, and an
installed package never changes. Older cache directories beside it are removed.

The directory is the first writable of: the package's ``__pycache__`` (an editable install, or
site-packages in a virtual environment), the user's ``~/.cache/micronav`` (``$XDG_CACHE_HOME``),
a per-user directory under the system temp directory (a read-only installation with no
writable home). A ``NUMBA_CACHE_DIR`` the user set is left alone. The cost at import is one
read of the kernel modules (~1 MB, a few ms): ``micronav --help`` stays instant.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys

_PREFIX = "numba-"


def writable_dir(path: str) -> bool:
    """True if ``path`` exists or can be made and is writable (``os.access``: permissions and
    read-only mounts; numba itself tries a temporary file, which costs tempfile's import)."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def kernel_source_key(package_dir: str) -> str:
    """A hash of the path and text of every module under ``package_dir`` that defines a numba
    kernel (its text holds ``njit``), 12 hex digits."""
    h = hashlib.sha1()
    for root, dirs, files in os.walk(package_dir):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if not name.endswith(".py"):
                continue
            path = os.path.join(root, name)
            try:
                with open(path, "rb") as fh:
                    text = fh.read()
            except OSError:
                continue
            if b"njit" in text:
                h.update(os.path.relpath(path, package_dir).encode())
                h.update(text)
    return h.hexdigest()[:12]


def _prune(base: str, keep: str) -> None:
    """Remove the other ``numba-*`` cache directories in ``base`` (best effort: another
    process may be using one; it then recompiles)."""
    try:
        names = os.listdir(base)
    except OSError:
        return
    for name in names:
        if name.startswith(_PREFIX) and name != keep:
            shutil.rmtree(os.path.join(base, name), ignore_errors=True)


def configure_cache(package_dir: str | None = None, environ=os.environ, writable=writable_dir) -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to the kernel-source-keyed directory (module docstring) unless
    the user set one; returns the directory set, or None when the user's choice stands.
    ``environ`` (a mapping) and ``writable`` (a predicate on a directory path) are the
    process's unless given (tests)."""
    if environ.get("NUMBA_CACHE_DIR"):
        return None
    package_dir = os.fspath(package_dir) if package_dir is not None else os.path.dirname(os.path.abspath(__file__))
    name = _PREFIX + kernel_source_key(package_dir)
    home_cache = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    bases = [os.path.join(package_dir, "__pycache__")]
    if not home_cache.startswith("~"):
        bases.append(os.path.join(home_cache, "micronav"))
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else "user"
    bases.append(os.path.join(tempfile.gettempdir(), f"micronav-numba-cache-{uid}"))
    for base in bases:
        target = os.path.join(base, name)
        if writable(target):
            _prune(base, name)
            break
    environ["NUMBA_CACHE_DIR"] = target
    if "numba" in sys.modules:  # numba read its configuration already
        sys.modules["numba"].config.CACHE_DIR = target
    return target
