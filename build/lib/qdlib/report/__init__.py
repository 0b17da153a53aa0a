"""Stage 8, report: the results page written from a run's files.

- :mod:`~qdlib.report.run_files`: what the page reads (study and chain JSON, the code's commit,
  the config files, job benchmarks by rule kind);
- :mod:`~qdlib.report.format`: significant figures, percentages and Markdown tables;
- :mod:`~qdlib.report.results_page`: ``results/summary.md``, the tables of a run (studies,
  picks, SVM, pitch validation, Poisson convergence, job times).
"""
