"""On-site U in the device's own electrostatics: the carrier's image charges.

The bare ``U`` of :mod:`qdlib.hubbard.coulomb` puts the carrier in one infinite medium. In the
device it sits below a layered dielectric (vacuum, eps 10, eps 16 by default) under metal gates (at
fixed voltages, so for the carrier's own field they are grounded), with the grounded top face
of the Poisson box above. Below, the substrate is a half-space: the box's grounded bottom face
(130 nm below the 2DEG by default) is a truncation of the unit potentials, not a back gate, and
as an image plane it would move ``U`` by about 1 %. The carrier's own field is split as

.. math::

    \\phi = \\phi_{stack} + \\phi_{metal}, \\qquad U = k \\int \\rho\\, \\phi,
    \\qquad k = e^2/(4\\pi\\epsilon_0) = 2\\,Ry^* a_B^* \\epsilon_r,

with ``rho(r) = |w(x, y)|^2 xi^2(z)`` the carrier's density:

1. ``phi_stack``: the layers without metal, laterally unbounded, grounded on top, the bottom
   layer continued to infinity. Per lateral wavenumber ``q`` the 1D problem

   .. math:: -(\\epsilon \\phi')' + \\epsilon q^2 \\phi = 4 \\pi \\xi^2(z),
             \\qquad \\phi(0) = 0, \\qquad
             \\epsilon_b \\phi'(z_b) = -\\epsilon_b q\\, \\phi(z_b),

   the last condition being exact for the decay ``exp(-q (z - z_b))`` into the substrate
   below the box's bottom ``z_b``. It is solved by finite volumes on a fine ``z`` grid (cells
   of 0.25 nm at the carrier), ``G(q) = int xi^2 phi``, and
   ``U_stack = k/(2 pi)^2 int d^2q |rho(q)|^2 G(q)``, the polar quadrature of
   :func:`qdlib.hubbard.coulomb.coulomb_fourier` with the kernel ``G eps_slab q / (2 pi)`` in place
   of the well's form factor. Translation-invariant, it needs no lateral box.
2. ``phi_metal``: harmonic in the box (the layered operator of
   :class:`qdlib.electrostatics.poisson.PoissonProblem`), ``-phi_stack`` on the gate nodes (the
   total is zero
   on metal), zero on the faces and on the sides, in a box ``margin_nm`` wider on every side
   than the design's (each gate's edge coverage continued: the leads run on,
   :func:`widened`) and ``depth_nm`` deep below the 2DEG (the bottom layer continued in
   growing cells, :func:`deepened`). ``phi_stack`` on the gate planes is a zero-padded FFT of
   the density (period twice the box; below a grounded top the field along a plane falls off
   as ``r^-3``, so the periodic copies add little). The sides are grounded, not Neumann as for
   the unit potentials: ``phi_stack`` belongs to one carrier in an unbounded plane, and
   Neumann sides would mirror it into a lattice of carriers whose mean potential the gates
   then carry (a spurious term of order ``1/area`` that grows with the depth); the grounded
   sides' odd images cancel at long range. The metal's sources are the charges the carrier
   induces on the gates next to the grounded top face: dipoles. ``docs/design.md`` measures
   the margin and the depth.

The report splits ``U = bare + stack image + metal``: ``bare`` is the free-space ``U`` in the
carrier layer's permittivity (:func:`qdlib.hubbard.coulomb.coulomb_fourier`), the stack image is
``U_stack - bare``: both by the same quadrature, so their difference carries no
discretisation of the singular bare part.

The carrier's ``z`` profile is the lowest state of an infinite square well of width ``W``,
``xi^2(z) = (2/W) sin^2(pi (z - z_2DEG)/W)`` on ``[z_2DEG, z_2DEG + W]``: just below the 2DEG
plane, in the layer beneath it (a heterointerface 2DEG lies on its high-permittivity side).
The slab must lie inside that one layer.

References: the image charges of a grounded plane and of a dielectric interface, Jackson,
*Classical Electrodynamics*, 3rd ed., sections 2.1 and 4.4 (the tests' closed forms).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy import linalg, ndimage
from scipy.fft import irfft2, rfft2
from scipy.interpolate import CubicSpline

from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.hubbard.coulomb import coulomb_fourier
from qdlib.layouts.design import from_dataset
from qdlib.layouts.gates import GateDesign, LateralGrid
from qdlib.layouts.heterostructure import CarrierSlab, StackGrid, carrier_slab
from qdlib.material import Material

__all__ = [
    "METAL_DEPTH_NM",
    "METAL_MARGIN_NM",
    "DeviceElectrostatics",
    "ScreenedU",
    "deepened",
    "device_electrostatics",
    "widened",
]

DZ_FINE_NM = 0.25
"""Largest cell of the 1D ``z`` grid in and next to the carrier's slab (nm)."""

DZ_GROWTH = 0.05
"""Away from the slab a cell may be this fraction of its distance from it (the fields there
are smooth exponentials)."""

DEEP_RATIO = 1.25
"""Growth of the cells :func:`deepened` adds below the box."""

METAL_DEPTH_NM = 1000.0
"""Default bottom face of the metal part's box below the 2DEG (nm)."""

METAL_MARGIN_NM = 100.0
"""Default margin the metal part's box adds on every side of the design's (nm)."""

_Q_TABLE = 1025
"""Nodes of the uniform ``q`` table the fields on the gate planes are splined on."""

_FFT_PAD = 2
"""Period of the FFT of the gate-plane field, in box widths."""


def deepened(stack: StackGrid, depth_nm: float) -> StackGrid:
    """``stack`` with cells of the bottom layer's permittivity added below it, growing by
    :data:`DEEP_RATIO` from its last spacing, until the bottom lies ``depth_nm`` below the
    2DEG (unchanged if it already does)."""
    z = list(stack.z_nm)
    step = z[-1] - z[-2]
    target = stack.z_nm[stack.k_2deg] + float(depth_nm)
    while z[-1] < target - 1e-9:
        step *= DEEP_RATIO
        z.append(z[-1] + step)
    added = len(z) - stack.nz
    eps = np.concatenate([stack.eps_segment, np.full(added, stack.eps_segment[-1])])
    return replace(stack, z_nm=np.asarray(z), eps_segment=eps)


def widened(design: GateDesign, margin_nm: float) -> GateDesign:
    """``design`` on a lateral grid ``margin_nm`` (rounded up to whole cells) wider on every
    side, each gate's coverage on the box's edge continued outwards: gates that reach the
    edge run on as leads, the others stay inside."""
    if not (np.isfinite(margin_nm) and margin_nm >= 0):
        raise ValueError(f"margin_nm must be finite and >= 0, got {margin_nm!r}")
    grid = design.grid
    h = grid.spacing_nm
    n = int(np.ceil(float(margin_nm) / h - 1e-9))
    if n == 0:
        return design
    steps = h * np.arange(1, n + 1)
    x = np.concatenate([grid.x_nm[0] - steps[::-1], grid.x_nm, grid.x_nm[-1] + steps])
    y = np.concatenate([grid.y_nm[0] - steps[::-1], grid.y_nm, grid.y_nm[-1] + steps])
    coverage = np.pad(design.coverage, ((0, 0), (n, n), (n, n)), mode="edge")
    return replace(design, coverage=coverage, grid=LateralGrid(x_nm=x, y_nm=y))


@dataclass(frozen=True)
class ScreenedU:
    """On-site ``U`` per dot in the device's electrostatics (meV, module docstring).

    ``U_meV = bare_meV + stack_meV + metal_meV``: the free-space ``U`` in the carrier layer's
    permittivity, the image part of the layers without metal (dielectric interfaces, the top
    face), and the gates' part.
    """

    U_meV: np.ndarray
    bare_meV: np.ndarray
    stack_meV: np.ndarray
    metal_meV: np.ndarray


class _LayeredKernel:
    """The per-wavenumber 1D problem of the layers without metal (module docstring, item 1)."""

    def __init__(self, stack: StackGrid, slab: CarrierSlab) -> None:
        self.z, self.eps = _fine_grid(stack, slab)
        self.dz = np.diff(self.z)
        self.eps_slab = slab.eps_r
        # The source: xi^2 at the nodes times the dual width, renormalised to 1.
        dual = np.zeros(self.z.size)
        dual[:-1] += self.dz / 2
        dual[1:] += self.dz / 2
        source = slab.density(self.z) * dual
        self.source = source / source.sum()
        # Where the stack's own nodes sit on the fine grid (for the field at the gates).
        self.stack_nodes = np.searchsorted(self.z, stack.z_nm - 1e-9)

    def field(self, q: float) -> np.ndarray:
        """``phi(q; z)`` (nm) on the fine nodes for ``q`` (nm^-1): zero on the top face,
        decaying as ``exp(-q z)`` into the substrate below the last node."""
        g = self.eps / self.dz
        mass = self.eps * self.dz / 2 * q * q
        diag = np.zeros(self.z.size)
        diag[:-1] += g + mass
        diag[1:] += g + mass
        diag[-1] += self.eps[-1] * q  # the flux -eps phi' into the half-space below
        ab = np.zeros((2, self.z.size - 1))
        ab[0, 1:] = -g[1:]
        ab[1] = diag[1:]
        phi = np.zeros(self.z.size)
        phi[1:] = linalg.solveh_banded(ab, 4 * np.pi * self.source[1:], check_finite=False)
        return phi

    def relative(self, q: np.ndarray) -> np.ndarray:
        """``G(q) eps_slab q / (2 pi)``: the kernel relative to the strictly 2D law in the
        slab's permittivity, for :func:`qdlib.hubbard.coulomb.coulomb_fourier`."""
        G = np.array([self.source @ self.field(qi) for qi in np.ravel(q)])
        return G.reshape(np.shape(q)) * self.eps_slab * np.asarray(q) / (2 * np.pi)

    def at_nodes(self, q_max: float, nodes: np.ndarray) -> CubicSpline:
        """``phi(q; z_nodes)``, a cubic spline on ``[0, q_max]``."""
        q = np.linspace(0.0, q_max, _Q_TABLE)
        return CubicSpline(q, np.array([self.field(qi)[nodes] for qi in q]), axis=0)


def _fine_grid(stack: StackGrid, slab: CarrierSlab) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (nm) and segment permittivities of the 1D grid: the stack's nodes and the slab's
    bottom, each segment split into cells of at most ``max(DZ_FINE_NM, DZ_GROWTH d)``, ``d``
    its distance from the slab."""
    top, bottom = slab.z_top_nm, slab.z_top_nm + slab.width_nm
    base = np.union1d(stack.z_nm, [bottom])
    # the permittivity of each base segment: that of the stack segment holding its midpoint
    mid = 0.5 * (base[:-1] + base[1:])
    eps_base = stack.eps_segment[np.searchsorted(stack.z_nm, mid) - 1]
    nodes, eps = [base[:1]], []
    for a, b, e in zip(base[:-1], base[1:], eps_base, strict=True):
        d = max(0.0, a - bottom, top - b)
        n = int(np.ceil((b - a) / max(DZ_FINE_NM, DZ_GROWTH * d) - 1e-9))
        nodes.append(np.linspace(a, b, n + 1)[1:])
        eps.append(np.full(n, e))
    return np.concatenate(nodes), np.concatenate(eps)


class DeviceElectrostatics:
    """The carrier's image charges in one design (gates, stack, lateral grid).

    Parameters
    ----------
    design, stack
        The gates and the vertical grid of the unit potentials (``design.nc``,
        :func:`qdlib.layouts.design.from_dataset`).
    well_width_nm
        The carrier's ``W`` (``hubbard.well_width_nm``), > 0.
    depth_nm
        Bottom face of the metal part's box this far below the 2DEG (:func:`deepened`);
        ``None``: the box's own.
    margin_nm
        The metal part's box this much wider on every side (:func:`widened`).
    rtol
        Relative residual of the metal part's Poisson solve.
    """

    def __init__(
        self,
        design: GateDesign,
        stack: StackGrid,
        *,
        well_width_nm: float,
        depth_nm: float | None = METAL_DEPTH_NM,
        margin_nm: float = METAL_MARGIN_NM,
        rtol: float = 1e-8,
    ) -> None:
        self.box = design.grid  # the design's own box, where the dots must stay
        self.design = widened(design, margin_nm)
        self.slab = carrier_slab(stack, well_width_nm)
        self.stack = stack if depth_nm is None else deepened(stack, depth_nm)
        self.rtol = float(rtol)
        self._kernel = _LayeredKernel(stack, self.slab)
        ny, nx = self.design.grid.shape
        h = self.design.grid.spacing_nm
        self._fft_shape = (_FFT_PAD * ny, _FFT_PAD * nx)
        qy = 2 * np.pi * np.fft.fftfreq(self._fft_shape[0], h)
        qx = 2 * np.pi * np.fft.rfftfreq(self._fft_shape[1], h)
        q = np.hypot(qy[:, None], qx[None, :])
        k0, k1 = stack.gate_k
        self._planes = np.arange(max(k0, 1), min(k1, stack.nz - 2) + 1)
        at_planes = self._kernel.at_nodes(float(q.max()), self._kernel.stack_nodes[self._planes])
        self._G_planes = at_planes(q)  # (2 ny, nx + 1, plane)
        self._problem: PoissonProblem | None = None

    @property
    def problem(self) -> PoissonProblem:
        """The design's Poisson operator on the metal part's box (built on first use)."""
        if self._problem is None:
            self._problem = PoissonProblem(self.design, self.stack, grounded_sides=True)
        return self._problem

    def screened_U(
        self,
        orbitals: ArrayLike,
        x_nm: ArrayLike,
        y_nm: ArrayLike,
        *,
        material: Material,
        shift_nm: ArrayLike | None = None,
    ) -> ScreenedU:
        """``U`` of each orbital in this device (module docstring).

        Parameters
        ----------
        orbitals
            ``(N, ny, nx)`` dot orbitals (nm^-1) on the uniform window grid ``x_nm``,
            ``y_nm`` (each normalised, as :class:`qdlib.hubbard.model.HubbardParameters` gives).
        material
            Gives ``k = e^2/(4 pi eps0)`` (its ``eps_r`` cancels).
        shift_nm
            ``(N, 2)`` displacement that puts each orbital under its own gates of this
            (nominal) design: for a pitch other than its own, nominal minus the dot centre
            at that pitch. Default: none. Only the metal part depends on it.
        """
        w = np.asarray(orbitals, dtype=float)
        if w.ndim != 3:
            raise ValueError(f"orbitals must be (N, ny, nx), got shape {w.shape}")
        n = w.shape[0]
        x, y = np.asarray(x_nm, dtype=float), np.asarray(y_nm, dtype=float)
        h = float(x[1] - x[0])
        shifts = np.zeros((n, 2)) if shift_nm is None else np.asarray(shift_nm, dtype=float)
        k_coulomb = 2 * material.rydberg_meV * material.bohr_radius_nm * material.eps_r
        in_slab = replace(material, eps_r=self.slab.eps_r)
        width = self.slab.width_nm
        bare = np.array([coulomb_fourier(wi, h, width, in_slab) for wi in w])
        layered = np.array(
            [coulomb_fourier(wi, h, width, in_slab, kernel=self._kernel.relative) for wi in w]
        )
        densities = [self._on_poisson_grid(wi, x, y, s) for wi, s in zip(w, shifts, strict=True)]
        metal = k_coulomb * self._metal(densities)
        return ScreenedU(layered + metal, bare, layered - bare, metal)

    def _on_poisson_grid(
        self, orbital: np.ndarray, x_nm: np.ndarray, y_nm: np.ndarray, shift: np.ndarray
    ) -> np.ndarray:
        """The density ``|w|^2`` moved by ``shift`` onto the Poisson lateral grid (cubic
        spline, clipped at zero and renormalised; nm^-2).

        Raises
        ------
        ValueError
            More than 1e-3 of the density would land outside the design's box.
        """
        box, grid = self.box, self.design.grid
        h_w = float(x_nm[1] - x_nm[0])
        density = orbital**2
        inside_x = (x_nm + shift[0] >= box.x_nm[0]) & (x_nm + shift[0] <= box.x_nm[-1])
        inside_y = (y_nm + shift[1] >= box.y_nm[0]) & (y_nm + shift[1] <= box.y_nm[-1])
        outside = 1.0 - float(density[np.ix_(inside_y, inside_x)].sum() / density.sum())
        if outside > 1e-3:
            raise ValueError(
                f"{outside:.3f} of a dot's density lies outside the Poisson box once moved "
                f"under its gates (shift {np.round(shift, 1).tolist()} nm): enlarge grid.size_nm "
                "or reduce hubbard.margin_nm"
            )
        cols = (grid.x_nm - shift[0] - x_nm[0]) / h_w
        rows = (grid.y_nm - shift[1] - y_nm[0]) / float(y_nm[1] - y_nm[0])
        rho = ndimage.map_coordinates(
            density, np.meshgrid(rows, cols, indexing="ij"), order=3, mode="constant"
        )
        rho = np.clip(rho, 0.0, None)
        return rho / (float(rho.sum()) * grid.spacing_nm**2)

    def _gate_field(self, density: np.ndarray) -> np.ndarray:
        """``phi_stack / k`` (nm^-1) of ``density`` on the gate planes, ``(ny, nx, plane)``:
        ``int d^2q/(2 pi)^2 rho(q) phi(q; z) exp(i q.r)`` as a zero-padded FFT."""
        ny, nx = density.shape
        # rho(q) = h^2 DFT and d^2q/(2 pi)^2 = 1/(N h^2): the h^2 cancel
        spectrum = rfft2(density, s=self._fft_shape)
        field = irfft2(spectrum[:, :, None] * self._G_planes, s=self._fft_shape, axes=(0, 1))
        return field[:ny, :nx]

    def _metal(self, densities: list[np.ndarray]) -> np.ndarray:
        """``U_metal / k`` (nm^-1) of each density: one Poisson solve each."""
        if self._planes.size == 0:  # every gate on the grounded top face
            return np.zeros(len(densities))
        problem, grid = self.problem, self.design.grid
        z_idx, j_idx, i_idx = np.unravel_index(problem.fixed, problem.shape)
        ny, nx = grid.shape
        inside = (j_idx % (ny - 1) != 0) & (i_idx % (nx - 1) != 0)
        on_gate = np.isin(z_idx, self._planes) & inside
        plane_of = np.searchsorted(self._planes, z_idx[on_gate])
        values = np.zeros((len(densities), problem.fixed.size))
        for d, density in enumerate(densities):
            field = self._gate_field(density)
            values[d, on_gate] = -field[j_idx[on_gate], i_idx[on_gate], plane_of]
        solutions = problem.solve_dirichlet(values, rtol=self.rtol)
        # int xi^2(z) sum_xy rho h^2 phi_metal(x, y, z) dz, phi linear between the planes
        z_q = np.linspace(self.slab.z_top_nm, self.slab.z_top_nm + self.slab.width_nm, 257)
        xi2 = self.slab.density(z_q)
        h = grid.spacing_nm
        out = np.empty(len(densities))
        for d, (rho, sol) in enumerate(zip(densities, solutions, strict=True)):
            column = np.einsum("kji,ji->k", sol.phi, rho) * h * h
            out[d] = np.trapezoid(xi2 * np.interp(z_q, self.stack.z_nm, column), z_q)
        return out


def device_electrostatics(design: xr.Dataset, well_width_nm: float) -> DeviceElectrostatics | None:
    """The image charges of the design stored in ``design`` (a ``design.nc``), or ``None``
    for a strictly 2D carrier (``well_width_nm = 0``: no finite self-image at an interface)
    or a record written without its gates."""
    if float(well_width_nm) == 0 or "coverage" not in design:
        return None
    gates, stack = from_dataset(design)
    return DeviceElectrostatics(gates, stack, well_width_nm=well_width_nm)
