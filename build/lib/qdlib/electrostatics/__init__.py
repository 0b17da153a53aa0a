"""Stage 2, electrostatics: unit potentials of every gate at the 2DEG, and the pitch.

- :mod:`~qdlib.electrostatics.poisson`: the finite-volume Poisson problem of a design;
- :mod:`~qdlib.electrostatics.multigrid`: its geometric multigrid and block CG;
- :mod:`~qdlib.electrostatics.unit_potentials`: one solve per gate, as a Dataset;
- :mod:`~qdlib.electrostatics.richardson`: Richardson extrapolation on a patch around the dots;
- :mod:`~qdlib.electrostatics.potential`: ``V = q (phi_0 + sum_g Z_g phi_g)`` and the check of
  a potential map's grid;
- :mod:`~qdlib.electrostatics.pitch`: a pitch realised by re-placed gates, moved gates or
  translation;
- :mod:`~qdlib.electrostatics.translation`: the nominal potential translated to another pitch;
- :mod:`~qdlib.electrostatics.memory`: the peak memory of a Poisson job, from its grids.
"""
