"""Stage 3, single-particle states: Schrodinger solves, the N-site model, labels, SVM.

- :mod:`~qdlib.states.schrodinger`: the grid Hamiltonian and its lowest states;
- :mod:`~qdlib.states.window`: a potential at a pitch, cut to the dots' window;
- :mod:`~qdlib.states.lcho`: oscillator fits, the LCHO basis and Wannier-like dot orbitals;
- :mod:`~qdlib.states.sites`: the ``hubbard`` settings, the ``N``-site model ``e``, ``t`` and
  its validity (the projection-weight floor), below the labels that use it;
- :mod:`~qdlib.states.labels`: the tight-binding labels of a potential;
- :mod:`~qdlib.states.trainset`: the labelled training set, in shards;
- :mod:`~qdlib.states.svm`: the SVM voltage filter trained on it.
"""
