"""The contract of every measurement model.

A model has a unique ``name`` and a method ``linearize(context) -> Linearized | None``
(None when it has nothing to say at that instant). ``Linearized`` carries the *error-state*
measurement: ``y = h(x_hat) - z`` (predicted minus measured) with ``y = H dX + v``,
``v ~ N(0, R)``, dX being estimated-minus-true in the filter's state layout. A new sensor is
a new file with such a class; the filters only ever see ``Linearized``.

The compiled path: each model module also holds its numba row kernel (innovation, H row,
variance), which the model's ``linearize`` wraps and the main filter's fused correction calls
(:mod:`micronav.estimation.main_filter.correction_kernel`). The kernels address the state by
the column indices of :func:`kernel_columns`. The models are listed, with the group that says
how the filter processes them, in :data:`micronav.estimation.measurements.REGISTRY`
(docs/architecture.md, "Adding a measurement").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

#: the state blocks whose first column the row kernels receive, in this order (``cols[i]``)
KERNEL_BLOCKS = ("pos", "vel", "att", "bg", "clock_bias", "clock_drift", "clock_bias_prev", "alt_bias", "ba")


@dataclass(frozen=True)
class Linearized:
    """Scalar error-state measurement: ``y = H @ dX + v``, ``var(v) = R``."""

    name: str
    y: float
    H: np.ndarray
    R: float


class ScalarContext(NamedTuple):
    """What the main filter hands a registered scalar model's ``linearize``: its nav context
    (:class:`micronav.estimation.main_filter.NavContext`, at the sample's time) and the
    ``sample`` as the caller gave it to ``run_main_filter(..., scalars=...)``."""

    nav: object
    sample: object


class MeasurementModel(Protocol):
    name: str

    def linearize(self, context) -> Linearized | None: ...


def kernel_columns(layout) -> np.ndarray:
    """First column of each of :data:`KERNEL_BLOCKS` in ``layout`` (int64, -1 where the layout
    has no such block): the ``cols`` argument of every row kernel."""
    out = np.full(len(KERNEL_BLOCKS), -1, dtype=np.int64)
    for i, name in enumerate(KERNEL_BLOCKS):
        if name in dict(layout.blocks):
            out[i] = getattr(layout, name).start
    return out


def require_columns(cols: np.ndarray, names, model: str) -> None:
    """Raise when ``cols`` (:func:`kernel_columns`) lacks one of the blocks ``names``."""
    missing = [nm for nm in names if cols[KERNEL_BLOCKS.index(nm)] < 0]
    if missing:
        raise ValueError(f"{model}: the state layout needs the block(s) {', '.join(missing)}")
