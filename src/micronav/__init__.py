"""micronav: positioning the antenna phase centre (APC) of an airborne SAR to millimetres.

Conventions (defined once, in full, in ``docs/conventions.md``):

* Frames: ``e`` ECEF (the paper's ZSSK), ``n`` the normal local-level frame at the
  aircraft (the paper's NSK: x north, y up, z east), ``ksk`` the session frame (the
  normal frame frozen at the session start t0, fixed to ECEF), ``b`` the body frame
  (the paper's SSK: x forward, y up, z starboard).
* ``C_a_b`` is the direction-cosine matrix that takes a vector in frame b into frame a:
  ``vec_a = C_a_b @ vec_b`` and ``C_a_c = C_a_b @ C_b_c``.
* Array names end in their frame: ``pos_e``, ``vel_ksk``, ``lever_apc_b``.
* SI units and radians inside; engineering units only at the edges (``core.units``).
* Time-series arrays are time first, shape ``(N, 3)`` or ``(N, 3, 3)``.
"""

__version__ = "0.1.0"

from micronav._numba_cache import configure_cache as _configure_cache

_configure_cache()
