"""Old name of :mod:`micronav.estimation.state_layout` (docs/architecture.md): the same module object."""
import sys

from micronav.estimation import state_layout as _state_layout

sys.modules[__name__] = _state_layout
