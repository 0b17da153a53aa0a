"""Time the many-body certificate of a two-dot pick and of a 2x2 plaquette at half filling.

Two dots: the default model design (as ``benchmarks/hubbard.py``: h = 5 nm, ~15 s of Poisson
first) at P0 = P1 = 1.2 V, B0 = B2 = -2 V, B1 = +0.72 V, its 69 x 49 node window; the
certificate at the default M (``qdlib.hubbard.certificate.ManyBodySettings``). Plaquette: four
wells of hbar w = 12 meV at the default plaquette's pitch (105 nm) and window (120 nm margin,
h = 5 nm: 70 x 70 nodes), four carriers in the M the default ``max_determinants`` allows.
Baseline, in the same process: one ``hubbard_parameters`` call on the same potential (the
single-particle card). Targets (issue 30): two dots within 5 s, the plaquette within 60 s on
2 cores.

Run: ``.venv/bin/python benchmarks/manybody.py [--repeat N]``.
"""

from __future__ import annotations

import argparse

import numpy as np
import xarray as xr
from hubbard import (  # benchmarks/hubbard.py, beside this file
    VOLTAGES,
    model_unit_potentials,
    seconds_per_call,
)

from qdlib.hubbard.certificate import ManyBodySettings, certify
from qdlib.hubbard.model import hubbard_parameters
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch

TARGET_TWO_DOTS_S = 5.0
TARGET_PLAQUETTE_S = 60.0
SETTINGS = HubbardSettings(coulomb="fourier")


def two_dot_window(material: Material) -> tuple[xr.DataArray, np.ndarray]:
    design, unit = model_unit_potentials()
    window = potential_at_pitch(unit, VOLTAGES, centres_nm=design.dot_centres_nm,
                                material=material)
    return window.potential, window.centres_nm


def plaquette_window(material: Material) -> tuple[xr.DataArray, np.ndarray]:
    pitch, hw, h = 105.0, 12.0, 5.0
    h2m = 2 * material.rydberg_meV * material.bohr_radius_nm**2
    x = np.arange(-(pitch / 2 + 120), pitch / 2 + 120 + h / 2, h)
    X, Y = np.meshgrid(x, x)
    centres = np.array([[sx, sy] for sy in (-pitch / 2, pitch / 2) for sx in (-pitch / 2,
                                                                             pitch / 2)])
    V = np.min([0.5 * hw**2 / h2m * ((X - cx) ** 2 + (Y - cy) ** 2) for cx, cy in centres],
               axis=0)
    return xr.DataArray(V, coords={"y": x, "x": x}, dims=("y", "x")), centres


def timed(name: str, potential: xr.DataArray, centres: np.ndarray, material: Material,
          repeat: int, target_s: float) -> None:
    settings = ManyBodySettings()
    hp = hubbard_parameters(potential, centres_nm=centres, material=material, settings=SETTINGS)
    base, _ = seconds_per_call(lambda: hubbard_parameters(
        potential, centres_nm=centres, material=material, settings=SETTINGS), repeat)
    cert_s, _ = seconds_per_call(lambda: certify(
        potential, hp, material=material, fd_order=SETTINGS.fd_order, settings=settings),
        max(1, repeat // 4))
    m = settings.orbitals_for(len(centres))
    print(f"{name}: window {potential.shape}, M = {m}: certificate {cert_s:.2f} s "
          f"(target {target_s:.0f} s: {'met' if cert_s <= target_s else 'MISSED'}), "
          f"{cert_s / base:.1f}x one hubbard_parameters call ({base:.3f} s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=4, help="timed calls per case")
    args = parser.parse_args()
    material = Material()
    timed("two dots", *two_dot_window(material), material, args.repeat, TARGET_TWO_DOTS_S)
    timed("plaquette", *plaquette_window(material), material, args.repeat,
          TARGET_PLAQUETTE_S)


if __name__ == "__main__":
    main()
