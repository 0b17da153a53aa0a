"""Stage 5, tables: Hubbard parameters swept over the design's own knobs, as Datasets.

- :mod:`~qdlib.tables.sweeps`: ``e``, ``t``, ``U`` against pitch and barrier voltage;
- :mod:`~qdlib.tables.validation`: pitch methods against direct re-placed solves;
- :mod:`~qdlib.tables.lattice`: an array's bonds against its barrier gates;
- :mod:`~qdlib.tables.convergence`: ``t`` against the grid, basis and Poisson spacing;
- :mod:`~qdlib.tables.svm_pitch`: the nominal SVM measured at other pitches;
- :mod:`~qdlib.tables.many_body`: the effective model over a barrier sweep, and the
  certificate's convergence in M and h.
"""
