"""Stage 4, Hubbard parameters: ``U``, ``J``, lever arms and virtual gates of the dots.

- :mod:`~qdlib.hubbard.coulomb`: the on-site Coulomb integral (vegas or Fourier);
- :mod:`~qdlib.hubbard.screening`: ``U`` in the device's own electrostatics;
- :mod:`~qdlib.hubbard.exchange`: ``J`` of a two-site, two-electron model;
- :mod:`~qdlib.hubbard.model`: ``e``, ``t``, ``U`` and ``J`` of a potential's dots;
- :mod:`~qdlib.hubbard.levels`: on-site levels and their lever arms;
- :mod:`~qdlib.hubbard.virtual_gates`: the Jacobian of the model in the gate voltages;
- :mod:`~qdlib.hubbard.interaction`: the two-electron Coulomb integrals ``(ij|kl)``;
- :mod:`~qdlib.hubbard.manybody`: full CI of a few carriers in the grid's orbitals;
- :mod:`~qdlib.hubbard.lattice_model`: the card's, the extended and the effective one-band
  models and their levels;
- :mod:`~qdlib.hubbard.effective`: the one-band model fitted to the device's levels, and
  whether one holds;
- :mod:`~qdlib.hubbard.certificate`: the many-body certificate of a pick.
"""
