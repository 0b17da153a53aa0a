"""The pitches a design is drawn and solved at: the pitch plan of a run.

:class:`PitchPlan` is ``bo.pitch_method`` with its box and spacing, built once from the
config; its :meth:`~PitchPlan.knots` are the pitches a model design is re-solved at
(:func:`stack_pitches`), read when the workflow plans its designs, and its
:meth:`~PitchPlan.search_box` the pitch box of a study. How a pitch is then realised in the
potential is :mod:`qdlib.electrostatics.pitch`'s.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = [
    "PITCH_METHODS",
    "PitchPlan",
    "stack_pitches",
]

PITCH_METHODS = ("replaced", "translation")
"""The values of ``bo.pitch_method``."""


def stack_pitches(
    bounds_nm: Sequence[float], nominal_nm: float, spacing_nm: float
) -> tuple[float, ...]:
    """The knots of a design's stack: ``low, low + s, ...`` up to ``high`` (``high`` itself
    always a knot, the last step shorter if ``s`` does not divide the box), and the nominal
    pitch, which is solved anyway (the design itself) and is what ``pitch_nm=None`` means.
    A grid knot within ``s/4`` of the nominal one is dropped: two knots that close would
    carry their solves' rasterisation noise into the spline amplified (a weight of ~13 for
    knots ``s/20`` apart, against < 2 for these). A fixed pitch (``low = high``) is one knot,
    with the nominal if it differs.

    Raises ``ValueError`` for a box that is not ``0 < low <= high`` or a spacing that is not
    > 0.
    """
    low, high = (float(b) for b in bounds_nm)
    if not 0 < low <= high:
        raise ValueError(f"pitch bounds must be 0 < low <= high nm, got {list(bounds_nm)}")
    if not spacing_nm > 0:
        raise ValueError(f"the pitch spacing must be > 0 nm, got {spacing_nm!r}")
    n = int(np.ceil((high - low) / spacing_nm - 1e-9))
    grid = {round(low + k * spacing_nm, 9) for k in range(n)} | {high}
    nominal = float(nominal_nm)
    close = {a for a in grid if 0 < abs(a - nominal) < spacing_nm / 4}
    if low == high:
        close = set()  # the fixed pitch itself is what the studies evaluate
    return tuple(sorted((grid - close) | {nominal}))


@dataclass(frozen=True)
class PitchPlan:
    """How the pitch of a study is realised, built once from the ``bo`` block.

    Attributes
    ----------
    method
        ``"replaced"``: a model design's gates re-placed at the pitch, Poisson solved at the knots
        of :meth:`knots` and splined between them (:class:`qdlib.electrostatics.pitch.PitchStack`);
        a design qdlib cannot re-place (image, shapes, GDSII, array) or a chain keeps its drawn
        pitch. ``"translation"``: the nominal potential translated
        (:mod:`qdlib.electrostatics.translation`), the paper's approximation.
    bounds_nm
        The pitch box ``(low, high)`` (nm); equal bounds fix the pitch.
    spacing_nm
        Spacing of the re-placed solves (nm).
    """

    method: Literal["replaced", "translation"] = "replaced"
    bounds_nm: tuple[float, float] = (90.0, 130.0)
    spacing_nm: float = 10.0

    def __post_init__(self) -> None:
        if self.method not in PITCH_METHODS:
            raise ValueError(f"pitch_method must be one of {PITCH_METHODS}, got {self.method!r}")
        low, high = (float(b) for b in self.bounds_nm)
        if not 0 < low <= high:
            raise ValueError(f"pitch bounds must be 0 < low <= high nm, got {[low, high]}")
        if not self.spacing_nm > 0:
            raise ValueError(f"the pitch spacing must be > 0 nm, got {self.spacing_nm!r}")
        object.__setattr__(self, "bounds_nm", (low, high))

    @classmethod
    def from_config(cls, bo: Mapping[str, Any]) -> PitchPlan:
        """From the ``bo`` block: ``pitch_method``, ``pitch_bounds_nm``, ``pitch_spacing_nm``
        (a key it leaves out keeps its default)."""
        default = cls()
        return cls(method=bo.get("pitch_method", default.method),
                   bounds_nm=tuple(bo.get("pitch_bounds_nm", default.bounds_nm)),
                   spacing_nm=float(bo.get("pitch_spacing_nm", default.spacing_nm)))

    @property
    def replaced(self) -> bool:
        """Whether a model design's pitch is its gates re-placed (a stack of solves)."""
        return self.method == "replaced"

    def knots(self, kind: str, nominal_nm: float) -> tuple[float, ...]:
        """The pitches a design of ``kind`` is solved at (:func:`stack_pitches`); ``()``
        where no stack realises the pitch (translation, a design qdlib cannot re-place, or a
        box that holds no pitch but the nominal)."""
        if not self.replaced or kind != "model":
            return ()
        knots = stack_pitches(self.bounds_nm, float(nominal_nm), self.spacing_nm)
        return knots if len(knots) >= 2 else ()

    def search_box(
        self, nominal_nm: float, stack_bounds_nm: tuple[float, float] | None
    ) -> tuple[float, float]:
        """The pitch box a study searches (nm): the whole box by translation or over a
        design's stack (``stack_bounds_nm``, the pitches it was solved for); the drawn pitch
        where the gates are re-placed but the design has no stack. Raises ``ValueError``
        for a box the stack does not cover."""
        low, high = self.bounds_nm
        if not self.replaced:
            return low, high
        if stack_bounds_nm is None:
            return float(nominal_nm), float(nominal_nm)
        s_low, s_high = stack_bounds_nm
        if low < s_low - 1e-9 or high > s_high + 1e-9:
            raise ValueError(
                f"bo.pitch_bounds_nm [{low}, {high}] reach beyond the design's solved pitches "
                f"[{s_low}, {s_high}] nm: rerun its pitch stack for these bounds"
            )
        return low, high
