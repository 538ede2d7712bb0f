"""The APC error seen as SAR images (docs/sar.md): point targets of a mapping
session simulated as range-compressed echoes from the TRUE APC trajectory, focused by
time-domain back-projection with the true, the ESTIMATED and the autofocused (PGA)
trajectory, and analysed as SAR engineers do (IRW, PSLR, ISLR, shift, phase).

Modules: :mod:`.windows` (weighting windows and their theory), :mod:`.focus` (radar
parameters, Hermite interpolation, echoes, back-projection), :mod:`.analysis` (point-target
analysis), :mod:`.pga` (phase gradient autofocus), :mod:`.session` (a run's session records
to target images), :mod:`.plots` and :mod:`.cli` (``micronav sar``). Importing this package
loads nothing numerical (``micronav --help`` stays instant).
"""
