"""Old name of :mod:`micronav.estimation.session` (the session run; docs/architecture.md): the same module object."""
import sys

from micronav.estimation import session as _session

sys.modules[__name__] = _session
