"""Measurement models, one module each (docs/architecture.md, "Adding a measurement").

A module holds the measurement's compiled row kernel (innovation, H row, variance; numba) and
the thin Python model around it that the tests and the Python paths call (the contract of
:mod:`.base`). :data:`REGISTRY` lists the models and the *group* that says how a filter
processes them:

* :data:`GROUP_FDE` -- per-satellite rows screened by the satellite fault detection and
  exclusion (:mod:`micronav.estimation.integrity`) before they are used: the pseudoranges;
* :data:`GROUP_AFTER_FDE` -- per-satellite rows used only where the same channel's
  :data:`GROUP_FDE` row was processed (not excluded): the pseudorange rates and the delta
  ranges (the epoch-to-epoch carrier phase, in place of a channel's rate where its carrier
  continues);
* :data:`GROUP_SCALAR` -- independent scalar updates after the GNSS rows of a node: the
  altimeter in the main filter, the radar line of sight and the carrier phase since the session
  start (a whole epoch at a time, its clock eliminated) in the session correction, and any
  new model (the main filter runs a registered scalar model's ``linearize`` at the nodes of
  its samples, :func:`micronav.estimation.main_filter.run_main_filter` ``scalars``).

The main filter's fused correction (:mod:`micronav.estimation.main_filter.correction_kernel`)
is composed from the registered kernels of its models (:func:`kernel`).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

from micronav.estimation.measurements import (altimeter, carrier_phase, delta_range, pseudorange, pseudorange_rate,
                                              radar_los)

#: groups (see the module docstring)
GROUP_FDE, GROUP_AFTER_FDE, GROUP_SCALAR = 0, 1, 2


@dataclass(frozen=True)
class Registration:
    """A measurement model: its ``name`` (the model's ``name``, :class:`.base.Linearized`),
    the ``module`` holding its row kernel (``rows_kernel`` for per-channel rows, else
    ``row_kernel``), its ``group`` and the ``filter`` that uses it (``"main"`` or
    ``"session"``)."""

    name: str
    module: ModuleType
    group: int
    filter: str

    @property
    def kernel(self):
        """The model's compiled row kernel."""
        return getattr(self.module, "rows_kernel", None) or self.module.row_kernel


#: every measurement model: one line each
REGISTRY: tuple[Registration, ...] = (
    Registration("pseudorange", pseudorange, GROUP_FDE, "main"),
    Registration("pseudorange_rate", pseudorange_rate, GROUP_AFTER_FDE, "main"),
    Registration("delta_range", delta_range, GROUP_AFTER_FDE, "main"),
    Registration("altimeter", altimeter, GROUP_SCALAR, "main"),
    Registration("radar_los_velocity", radar_los, GROUP_SCALAR, "session"),
    Registration("carrier_phase_tdcp", carrier_phase, GROUP_SCALAR, "session"),
)


def registered(name: str) -> Registration:
    """The registration of the model called ``name`` (ValueError if there is none)."""
    for r in REGISTRY:
        if r.name == name:
            return r
    raise ValueError(f"measurement {name!r} is not registered in micronav.estimation.measurements.REGISTRY "
                     f"(known: {', '.join(r.name for r in REGISTRY)})")


def kernel(name: str):
    """The compiled row kernel of the registered model ``name``."""
    return registered(name).kernel


def scalar_model(model) -> Registration:
    """The registration of ``model`` (an object with ``name`` and ``linearize(ScalarContext)``)
    if it is a registered main-filter scalar model, else ValueError."""
    r = registered(getattr(model, "name", repr(model)))
    if r.group != GROUP_SCALAR or r.filter != "main":
        raise ValueError(f"measurement {r.name!r} is registered as group {r.group} of the {r.filter!r} filter, not as "
                         f"a main-filter scalar (GROUP_SCALAR)")
    return r
