"""qdlib: Bayesian autotuning of gated quantum-dot Hubbard simulators.

The pipeline (see ``docs/design.md``): gate design -> 3D Poisson unit potentials ->
2D Schrodinger solves, tight-binding labels and an SVM filter -> LCHO Hubbard
parameters -> Bayesian optimisation of gate voltages and dot pitch.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("qdlib")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
