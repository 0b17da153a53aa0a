"""Stage 1, layouts: the device as drawn.

- :mod:`~qdlib.layouts.heterostructure`: the layer stack and its z grid;
- :mod:`~qdlib.layouts.gates`: the lateral grid, gate coverage, footprints and their checks;
- :mod:`~qdlib.layouts.shapes`: the model chain and ``shapes`` designs from footprints;
- :mod:`~qdlib.layouts.image`: designs from a lithography image and its legend;
- :mod:`~qdlib.layouts.gds`: designs from a GDSII layout;
- :mod:`~qdlib.layouts.arrays`: the rows x columns dot lattice;
- :mod:`~qdlib.layouts.pitches`: the pitch plan of a run (``bo.pitch_method``) and its knots;
- :mod:`~qdlib.layouts.design`: one entry point from a config design, and its NetCDF file.
"""
