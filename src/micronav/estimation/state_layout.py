"""Named state layouts: blocks with slices, so no code computes offsets by hand."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class StateLayout:
    """An ordered list of named blocks ``(name, size)``; ``layout.pos`` etc. are slices."""

    blocks: tuple[tuple[str, int], ...]
    _slices: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        slices, i = {}, 0
        for name, size in self.blocks:
            if name in slices:
                raise ValueError(f"state layout: block {name!r} appears twice")
            slices[name] = slice(i, i + size)
            i += size
        object.__setattr__(self, "_slices", slices)

    @property
    def n(self) -> int:
        return sum(size for _, size in self.blocks)

    def __getattr__(self, name: str) -> slice:
        try:
            return self.__dict__["_slices"][name]
        except KeyError:
            raise AttributeError(f"state layout has no block {name!r}") from None

    def __getitem__(self, name: str) -> slice:
        return self._slices[name]

    def names(self) -> list[str]:
        return [name for name, _ in self.blocks]

    def labels(self) -> list[str]:
        """One label per state, e.g. ``vel[1]``."""
        return [f"{name}[{i}]" for name, size in self.blocks for i in range(size)]


#: The paper's 15-state error vector (eq. 6, docs/model.md (M-45)): position, velocity, attitude (small angles
#: alpha, beta, gamma in the navigation frame), accelerometer systematic errors (body),
#: gyro systematic errors (body).
MICRONAV15 = StateLayout((("pos", 3), ("vel", 3), ("att", 3), ("ba", 3), ("bg", 3)))

#: The paper's noise vector xi of eq. (7), (M-46): gyro noise then accelerometer noise (body).
NOISE6 = StateLayout((("wg", 3), ("wa", 3)))
