"""Measure how smooth t is in the pitch when the model design's gates are re-placed.

Solves the default config's model design with its gates re-placed at pitches ``--step`` nm
apart (on the config's grid and ``poisson.lateral_refine``, or ``--refine``), computes ``|t|`` at
B0 = B2 = -2 V, P0 = P1 = 1.2 V and each ``--barrier`` value of B1 with the default
``hubbard`` settings (Fourier U), and prints ``|t|`` and the deviation of ``log |t|`` from a
quartic fit in the pitch. A physical t(a) is smooth; a deviation that alternates with the
period of one grid step of gate motion is the rasterisation of the gate edges
(``docs/design.md``, "Pitch by re-placed gates"). Run from the project root:

    .venv/bin/python tools/pitch_jitter.py [--step 2.5] [--refine 1] [--barrier 0.55 0.72]

About 10 s a pitch with ``--refine 1``, 60 s with 2 (two cores).
"""

from __future__ import annotations

import argparse

import numpy as np

from qdlib.config import effective, read
from qdlib.electrostatics.unit_potentials import unit_potentials_at
from qdlib.hubbard.model import hubbard_parameters
from qdlib.layouts.design import build_design
from qdlib.layouts.heterostructure import Heterostructure
from qdlib.material import Material
from qdlib.states.lcho import WellError
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="config/config.yaml")
    parser.add_argument("--low", type=float, default=90.0, help="first pitch (nm)")
    parser.add_argument("--high", type=float, default=130.0, help="last pitch (nm)")
    parser.add_argument("--step", type=float, default=2.5, help="pitch step (nm)")
    parser.add_argument("--refine", type=int, help="poisson.lateral_refine (default: config)")
    parser.add_argument("--barrier", type=float, nargs="+", default=[0.55, 0.72])
    args = parser.parse_args()

    cfg = effective(read(args.config))
    spec = {k: v for k, v in cfg["designs"]["model"].items() if k != "tables"}
    refine = args.refine or int(cfg["poisson"]["lateral_refine"])
    stack = Heterostructure.from_config(cfg["heterostructure"]).grid(
        float(cfg["heterostructure"]["dz_nm"])
    )
    material = Material.from_config(cfg["material"])
    settings = HubbardSettings.from_config(cfg["hubbard"] | {"coulomb": "fourier"})
    pitches = np.arange(args.low, args.high + 1e-9, args.step)
    t = np.full((len(args.barrier), pitches.size), np.nan)
    for p, a in enumerate(pitches):
        design = build_design(spec | {"pitch_nm": float(a)}, cfg["grid"])
        fine = build_design(spec | {"pitch_nm": float(a)}, cfg["grid"], refine=refine)
        unit = unit_potentials_at(
            fine,
            stack,
            design.grid,
            rtol=float(cfg["poisson"]["rtol"]),
            max_iter=int(cfg["poisson"]["max_iter"]),
            workers=int(cfg["poisson"]["workers"]),
        )
        for b, barrier in enumerate(args.barrier):
            voltages = {"B0": -2.0, "P0": 1.2, "B1": barrier, "P1": 1.2, "B2": -2.0}
            moved = potential_at_pitch(
                unit,
                voltages,
                centres_nm=design.dot_centres_nm,
                material=material,
                margin_nm=settings.margin_nm,
            )
            try:
                hp = hubbard_parameters(
                    moved.potential, centres_nm=moved.centres_nm, material=material,
                    settings=settings,
                )
            except WellError:
                continue
            t[b, p] = abs(hp.t_meV[0, 1])
        print(f"a = {a:6.2f} nm: |t| = {np.round(t[:, p], 5).tolist()} meV", flush=True)
    for b, barrier in enumerate(args.barrier):
        ok = np.isfinite(t[b]) & (t[b] > 0)
        if ok.sum() < 6:
            print(f"B1 = {barrier} V: too few valid pitches for the fit")
            continue
        log_t = np.log(t[b, ok])
        fit = np.polyval(np.polyfit(pitches[ok], log_t, 4), pitches[ok])
        dev = 100 * (log_t - fit)
        print(f"B1 = {barrier} V: log|t| - quartic fit (%) = {np.round(dev, 1).tolist()}; "
              f"rms {np.sqrt(np.mean(dev**2)):.1f} %")


if __name__ == "__main__":
    main()
