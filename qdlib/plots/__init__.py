"""The paper's figures from the workflow's results.

:mod:`qdlib.plots.data` computes what a figure shows (no drawing); :mod:`qdlib.plots.figures`
draws it with matplotlib and writes the PNG.
"""
