"""Layered heterostructure: dielectric stack and its vertical grid.

The stack is a list of layers from the top of the simulation box down. Depth ``z`` is
measured downward from the top face of the box (nm). Each layer gets a whole number of grid
cells, so every dielectric interface lies on a grid node and every vertical grid segment lies
inside exactly one layer: the vertical finite-volume conductance of a segment then uses that
layer's permittivity exactly, with no averaging across an interface.

The gates fill the layer named ``gate_layer`` (a layer of zero thickness is a plane of gates,
e.g. the pinned surface of the Davies-Larkin-Sukhorukov model). The 2DEG is the grid plane at
``two_deg_depth_nm``, which must lie on a node. The carrier's own ``z`` extent (for the
screened ``U``, :mod:`qdlib.hubbard.screening`) is a slab of width ``W`` just below that plane,
:func:`carrier_slab`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Layer:
    """One dielectric layer: ``thickness_nm`` >= 0 and relative permittivity ``eps_r`` > 0."""

    name: str
    thickness_nm: float
    eps_r: float

    def __post_init__(self) -> None:
        if not self.thickness_nm >= 0:
            raise ValueError(f"layer {self.name!r}: thickness_nm must be >= 0")
        if not self.eps_r > 0:
            raise ValueError(f"layer {self.name!r}: eps_r must be > 0")


@dataclass(frozen=True)
class StackGrid:
    """The vertical grid of a stack.

    Attributes
    ----------
    z_nm
        Node depths, shape ``(nz,)``, increasing, ``z_nm[0] = 0`` (top face).
    eps_segment
        Permittivity of each segment ``[z_k, z_k+1]``, shape ``(nz - 1,)``.
    gate_k
        Inclusive node range ``(k_top, k_bottom)`` of the gate layer.
    k_2deg
        Index of the 2DEG plane.
    """

    z_nm: np.ndarray
    eps_segment: np.ndarray
    gate_k: tuple[int, int]
    k_2deg: int

    @property
    def nz(self) -> int:
        return int(self.z_nm.size)

    def refined(self, factor: int) -> StackGrid:
        """Every segment split into ``factor`` equal ones: the spacing divided by ``factor``
        everywhere (re-rounding each layer at ``dz / factor``, as :meth:`Heterostructure.grid`
        would, need not divide every cell), the old nodes kept."""
        if isinstance(factor, bool) or int(factor) != factor or factor < 1:
            raise ValueError(f"factor must be an integer >= 1, got {factor!r}")
        f = int(factor)
        steps = np.diff(self.z_nm)
        inner = self.z_nm[:-1, None] + steps[:, None] * np.arange(f)[None, :] / f
        z_nm = np.append(inner.ravel(), self.z_nm[-1])
        return StackGrid(
            z_nm=z_nm,
            eps_segment=np.repeat(self.eps_segment, f),
            gate_k=(self.gate_k[0] * f, self.gate_k[1] * f),
            k_2deg=self.k_2deg * f,
        )


@dataclass(frozen=True)
class Heterostructure:
    """A layer stack, top to bottom, with the gate layer and the 2DEG depth.

    Parameters
    ----------
    layers
        Layers from the top of the box down.
    gate_layer
        Name of the layer the metal gates occupy (its full thickness).
    two_deg_depth_nm
        Depth of the 2DEG plane below the top face, nm.
    """

    layers: tuple[Layer, ...]
    gate_layer: str
    two_deg_depth_nm: float

    def __post_init__(self) -> None:
        names = [layer.name for layer in self.layers]
        if not names:
            raise ValueError("heterostructure needs at least one layer")
        if len(set(names)) != len(names):
            raise ValueError(f"heterostructure layer names must be unique, got {names}")
        if self.gate_layer not in names:
            raise ValueError(f"gate_layer {self.gate_layer!r} is not one of the layers {names}")
        if not 0 < self.two_deg_depth_nm < self.total_thickness_nm:
            raise ValueError(
                f"two_deg_depth_nm = {self.two_deg_depth_nm} must lie strictly inside the "
                f"stack (0, {self.total_thickness_nm}) nm"
            )
        top, bottom = self.gate_depths_nm
        if top <= self.two_deg_depth_nm <= bottom:
            raise ValueError("the 2DEG cannot lie inside the gate layer")

    @property
    def total_thickness_nm(self) -> float:
        return float(sum(layer.thickness_nm for layer in self.layers))

    @property
    def interfaces_nm(self) -> np.ndarray:
        """Depths of the layer boundaries, shape ``(n_layers + 1,)``, from 0."""
        return np.concatenate([[0.0], np.cumsum([la.thickness_nm for la in self.layers])])

    @property
    def gate_depths_nm(self) -> tuple[float, float]:
        """Depth of the top and bottom of the gate layer."""
        edges = self.interfaces_nm
        i = [layer.name for layer in self.layers].index(self.gate_layer)
        return float(edges[i]), float(edges[i + 1])

    def grid(self, dz_nm: float) -> StackGrid:
        """Vertical grid with target spacing ``dz_nm``, interfaces on nodes.

        Each layer of thickness ``T > 0`` gets ``max(1, round(T / dz_nm))`` equal cells, so the
        local spacing differs from ``dz_nm`` by at most a factor set by the rounding.
        """
        if not dz_nm > 0:
            raise ValueError(f"dz_nm must be > 0, got {dz_nm}")
        z = [0.0]
        eps = []
        for layer in self.layers:
            if layer.thickness_nm == 0:
                continue
            n = max(1, round(layer.thickness_nm / dz_nm))
            step = layer.thickness_nm / n
            z.extend(z[-1] + step * np.arange(1, n + 1))
            eps.extend([layer.eps_r] * n)
        z_nm = np.asarray(z)
        # Snap accumulated round-off back onto the exact interface depths.
        for edge in self.interfaces_nm:
            k = int(np.argmin(np.abs(z_nm - edge)))
            z_nm[k] = edge
        top, bottom = self.gate_depths_nm
        gate_k = (_node_index(z_nm, top, "gate layer top"), _node_index(z_nm, bottom, "bottom"))
        k_2deg = _node_index(z_nm, self.two_deg_depth_nm, "two_deg_depth_nm")
        return StackGrid(z_nm=z_nm, eps_segment=np.asarray(eps), gate_k=gate_k, k_2deg=k_2deg)

    @classmethod
    def from_config(cls, cfg: dict) -> Heterostructure:
        """Build from the ``heterostructure`` config block."""
        layers = tuple(
            Layer(
                name=str(la["name"]),
                thickness_nm=float(la["thickness_nm"]),
                eps_r=float(la["eps_r"]),
            )
            for la in cfg["layers"]
        )
        return cls(
            layers=layers,
            gate_layer=str(cfg["gate_layer"]),
            two_deg_depth_nm=float(cfg["two_deg_depth_nm"]),
        )


def _node_index(z_nm: np.ndarray, depth_nm: float, what: str) -> int:
    k = int(np.argmin(np.abs(z_nm - depth_nm)))
    if abs(z_nm[k] - depth_nm) > 1e-6 * max(1.0, depth_nm):
        raise ValueError(
            f"{what} at {depth_nm} nm is not on a grid node (nearest {z_nm[k]:.4g} nm): "
            "place it on a layer interface or choose dz_nm so it falls on a node"
        )
    return k


@dataclass(frozen=True)
class CarrierSlab:
    """Where the carrier sits: ``z_top_nm`` (the 2DEG plane), ``width_nm`` (``W``) and the
    permittivity ``eps_r`` of the layer holding it."""

    z_top_nm: float
    width_nm: float
    eps_r: float

    def density(self, z_nm: ArrayLike) -> np.ndarray:
        """``xi^2(z)`` (nm^-1), zero outside the slab."""
        u = (np.asarray(z_nm, dtype=float) - self.z_top_nm) / self.width_nm
        return np.where((u >= 0) & (u <= 1), 2 / self.width_nm * np.sin(np.pi * u) ** 2, 0.0)


def carrier_slab(stack: StackGrid, well_width_nm: float) -> CarrierSlab:
    """The carrier's slab below the 2DEG plane of ``stack`` (module docstring).

    Raises
    ------
    ValueError
        ``W <= 0`` (a strictly 2D carrier on an interface has no finite self-image), or a
        slab that leaves the box or crosses a dielectric interface.
    """
    width = float(well_width_nm)
    if not (np.isfinite(width) and width > 0):
        raise ValueError(
            f"hubbard.well_width_nm must be > 0 for the screened U, got {well_width_nm!r}"
        )
    z, k2 = stack.z_nm, stack.k_2deg
    top, bottom = float(z[k2]), float(z[k2]) + width
    if bottom > z[-1] + 1e-9:
        raise ValueError(
            f"the carrier's slab [{top}, {bottom}] nm leaves the box (bottom at {z[-1]} nm): "
            "deepen the last layer or reduce hubbard.well_width_nm"
        )
    inside = (z[:-1] < bottom - 1e-9) & (z[1:] > top + 1e-9)
    eps = np.unique(stack.eps_segment[inside])
    if eps.size != 1:
        raise ValueError(
            f"the carrier's slab [{top}, {bottom}] nm crosses a dielectric interface "
            f"(permittivities {eps.tolist()}): reduce hubbard.well_width_nm"
        )
    return CarrierSlab(top, width, float(eps[0]))
