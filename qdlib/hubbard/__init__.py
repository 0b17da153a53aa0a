"""Stage 4, Hubbard parameters: ``U``, ``J``, lever arms and virtual gates of the dots.

- :mod:`~qdlib.hubbard.coulomb`: the on-site Coulomb integral (vegas or Fourier);
- :mod:`~qdlib.hubbard.screening`: ``U`` in the device's own electrostatics;
- :mod:`~qdlib.hubbard.exchange`: ``J`` of a two-site, two-electron model;
- :mod:`~qdlib.hubbard.model`: ``e``, ``t``, ``U`` and ``J`` of a potential's dots;
- :mod:`~qdlib.hubbard.levels`: on-site levels and their lever arms;
- :mod:`~qdlib.hubbard.virtual_gates`: the Jacobian of the model in the gate voltages.
"""
