"""Bayesian optimisation of gate voltages and dot pitch for a target Hubbard model.

Modules, from the inside out:

- :mod:`~qdlib.tuning.loss`: what one trial scores (loss, penalty, the physics' verdict);
- :mod:`~qdlib.tuning.space`: the search box of voltages and pitch;
- :mod:`~qdlib.tuning.engine`: running and resuming an Optuna study;
- :mod:`~qdlib.tuning.results`: trial tables, the pick, Datasets, summaries, pooled seeds;
- :mod:`~qdlib.tuning.chain`: an ``N``-dot chain, one bond at a time;
- :mod:`~qdlib.tuning.physics`: the SVM and Hubbard callables a study drives;
- :mod:`~qdlib.tuning.warm_start`: first trials from the accepted training samples;
- :mod:`~qdlib.tuning.studies`: one entry point per kind of study, from config slices.
"""
