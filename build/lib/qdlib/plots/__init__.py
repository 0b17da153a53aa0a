"""Stage 7, plots: the paper's figures from the workflow's results.

What a figure shows is computed without drawing (:mod:`~qdlib.plots.data` for the layouts,
potentials and the SVM; :mod:`~qdlib.plots.tuning_data` for the studies, levels and
lattices); :mod:`~qdlib.plots.figures` (Figs. 1-4) and :mod:`~qdlib.plots.tuning_figures`
(Figs. 5-8, validation, lattices, samplers) draw it with matplotlib in the shared
:mod:`~qdlib.plots.style` and write the PNG; :mod:`~qdlib.plots.manybody_figure` draws the
picks' many-body level diagrams.
"""
