"""Old name of :mod:`micronav.estimation.state_layout` (issue 9, item 6): the same module object."""
import sys

from micronav.estimation import state_layout as _state_layout

sys.modules[__name__] = _state_layout
