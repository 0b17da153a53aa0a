"""Stage 6, tuning: Bayesian optimisation of gate voltages and dot pitch for a target Hubbard model.

Modules, from the inside out:

- :mod:`~qdlib.tuning.loss`: what one trial scores (loss, penalty, the targets' verdict);
- :mod:`~qdlib.tuning.space`: the search box of voltages and pitch;
- :mod:`~qdlib.tuning.plan`: what a study runs (:class:`~qdlib.tuning.plan.StudyPlan`) and where
  it lives (:class:`~qdlib.tuning.plan.StudyStore`);
- :mod:`~qdlib.tuning.settings`: the ``bo`` block and one study's entry of it, built once;
- :mod:`~qdlib.tuning.refine`: Newton steps on the virtual gates;
- :mod:`~qdlib.tuning.storage`: checking, opening, sharing and setting aside a study's storage;
- :mod:`~qdlib.tuning.input_provenance`: whether a study's input files were made by this config;
- :mod:`~qdlib.tuning.engine`: running and resuming an Optuna study;
- :mod:`~qdlib.tuning.results`: trial tables, the pick, Datasets, summaries, pooled seeds;
- :mod:`~qdlib.tuning.chain`, :mod:`~qdlib.tuning.chain_results`: an ``N``-dot chain, one bond
  at a time, and its Dataset and summary;
- :mod:`~qdlib.tuning.physics`: the SVM and Hubbard callables a study drives;
- :mod:`~qdlib.tuning.card`: the simulator card of a pick;
- :mod:`~qdlib.tuning.many_body_card`: its many-body certificate as card block and arrays;
- :mod:`~qdlib.tuning.certified`: trials judged on the effective model (targets on it);
- :mod:`~qdlib.tuning.warm_start`: first trials from the accepted training samples;
- :mod:`~qdlib.tuning.studies`: one entry point per kind of study, from the settings objects.
"""
