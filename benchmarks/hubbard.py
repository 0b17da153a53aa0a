"""Time one ``hubbard_parameters`` call on a paper-like two-dot potential.

The default model design (h = 5 nm lateral, dz = 2 nm, box 600 x 400 nm; ~15 s of Poisson first,
solved at 5 nm: the Poisson refinement changes the potential, not this cost) at P0 = P1 = 1.2 V, B0
= B2 = -2 V, B1 = +0.72 V (t ~ -0.86 meV), cut to the 69 x 49 node window (``docs/design.md``,
"Single-particle states"). Every method x Coulomb combination is timed on one BLAS thread (as in the
parallel study and shard rules), after a warm-up call that builds the cached grid operators, for the
default settings (``n_shell`` 6, fourth-order stencil) and the paper's (``n_shell`` 4, 5-point).
Targets: lcho + vegas under 0.5 s at 1 % precision of U, and the default within 1.5x of the paper's
settings (issue 12: the converged ``t`` may not cost more). The window at a pitch is timed both by
translation and from a stack of re-placed solves (``qdlib.electrostatics.pitch``, the default
pitch).

Run: ``.venv/bin/python benchmarks/hubbard.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import xarray as xr
from threadpoolctl import threadpool_limits

from qdlib.electrostatics.pitch import PitchStack
from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.unit_potentials import unit_potentials
from qdlib.hubbard.model import hubbard_parameters
from qdlib.layouts.gates import GateDesign, LateralGrid
from qdlib.layouts.heterostructure import Heterostructure, Layer
from qdlib.layouts.shapes import model_design
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch

VOLTAGES = {"B0": -2.0, "P0": 1.2, "B1": 0.72, "P1": 1.2, "B2": -2.0}
TARGET_S = 0.5
TARGET_RATIO = 1.5
PAPER = {"n_shell": 4, "fd_order": 2}


def seconds_per_call(call: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Median and minimum wall time of ``call`` over ``repeat`` calls, after one warm-up."""
    call()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), float(np.min(times))


def model_unit_potentials() -> tuple[GateDesign, xr.Dataset]:
    """The default model design (module docstring) and its unit potentials."""
    grid = LateralGrid.from_size(5.0, (600.0, 400.0))
    design = model_design(grid, pitch_nm=105.0)
    stack = Heterostructure(
        (Layer("vacuum", 30, 1), Layer("gates", 10, 10), Layer("spacer", 30, 10),
         Layer("well", 130, 16)),
        "gates", 70.0,
    ).grid(2.0)
    return design, unit_potentials(PoissonProblem(design, stack))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20, help="timed calls per case")
    args = parser.parse_args()

    material = Material()
    start = time.perf_counter()
    design, unit = model_unit_potentials()
    print(f"unit potentials: {time.perf_counter() - start:.1f} s")

    with threadpool_limits(limits=1):
        window = potential_at_pitch(
            unit, VOLTAGES, centres_nm=design.dot_centres_nm, material=material
        )
        med, _ = seconds_per_call(
            lambda: potential_at_pitch(unit, VOLTAGES, centres_nm=design.dot_centres_nm,
                                       material=material, pitch_nm=111.3),
            args.repeat,
        )
        print(f"window {window.potential.shape}; potential_at_pitch (translated): "
              f"{1e3 * med:.1f} ms")
        # The re-placed pitch: a stack of 6 knots (copies of this solve: the cost is the
        # spline's, whatever the potentials), each call at a new pitch (no cache hit).
        knots = (90.0, 100.0, 105.0, 110.0, 120.0, 130.0)
        replaced = PitchStack.from_solves(knots, [unit] * len(knots),
                                          [design.dot_centres_nm] * len(knots),
                                          nominal_pitch_nm=105.0)
        pitches = iter(np.linspace(91.0, 129.0, 10 * (args.repeat + 1)))
        spline, _ = seconds_per_call(
            lambda: potential_at_pitch(replaced, VOLTAGES, centres_nm=design.dot_centres_nm,
                                       material=material, pitch_nm=next(pitches)),
            args.repeat,
        )
        print(f"potential_at_pitch (re-placed gates, spline at a new pitch): {1e3 * spline:.1f} ms"
              f" ({spline / med:.2f}x translation)")
        print(f"{'settings':>8} {'method':>6} {'coulomb':>8} {'median':>9} {'min':>9} "
              f"{'t (meV)':>10} {'U (meV)':>8} {'sdev/U':>8}")
        lcho_vegas = {}
        for label, changes in (("paper", PAPER), ("default", {})):
            for method in ("lcho", "grid"):
                for coulomb in ("vegas", "fourier"):
                    settings = HubbardSettings(method=method, coulomb=coulomb, **changes)

                    def call(settings: HubbardSettings = settings):
                        return hubbard_parameters(
                            window.potential, centres_nm=window.centres_nm,
                            material=material, settings=settings,
                        )

                    hub = call()
                    med, fastest = seconds_per_call(call, args.repeat)
                    flag = ""
                    if (method, coulomb) == ("lcho", "vegas"):
                        lcho_vegas[label] = med
                        flag = "  (target met)" if med < TARGET_S else "  (TARGET MISSED)"
                    print(f"{label:>8} {method:>6} {coulomb:>8} {1e3 * med:7.1f}ms "
                          f"{1e3 * fastest:7.1f}ms {hub.t_meV[0, 1]:10.5f} {hub.U_meV[0]:8.4f} "
                          f"{hub.U_sdev_meV[0] / hub.U_meV[0]:8.1e}{flag}")
        ratio = lcho_vegas["default"] / lcho_vegas["paper"]
        verdict = "target met" if ratio <= TARGET_RATIO else "TARGET MISSED"
        print(f"lcho + vegas, default / paper settings: {ratio:.2f}x "
              f"(target <= {TARGET_RATIO}x: {verdict})")

if __name__ == "__main__":
    main()
