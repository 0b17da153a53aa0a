"""How the SVM filter, trained at the nominal pitch, does at other pitches.

The SVM sees only the window voltages (:class:`qdlib.states.svm.VoltageFilter`): a study gates every
pitch with the verdict of the nominal geometry. With the gates re-placed at each pitch
(:class:`qdlib.electrostatics.pitch.PitchStack`) the true label of a voltage vector changes with
the pitch, so
the filter's accuracy does too. :func:`svm_vs_pitch` measures it: the same voltage samples
(half of them accepted at the nominal pitch, :func:`balanced_samples`) labelled
(:func:`qdlib.states.trainset.evaluate_samples`) at each solved pitch, against the one SVM verdict.
A sample that the SVM rejects but that is acceptable there is a region the BO cannot reach at
that pitch (it scores the penalty); one it accepts but that is not acceptable costs a
Schrodinger solve before the N-site model's own check refuses it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from qdlib.electrostatics.pitch import PitchStack
from qdlib.io import Variable, build_dataset
from qdlib.states.svm import VoltageFilter
from qdlib.states.trainset import evaluate_samples

__all__ = ["balanced_samples", "svm_vs_pitch"]

_VARIABLES = {
    "label": Variable(("pitch", "sample"), "1", "true label at the pitch (1: accepted)"),
    "predicted": Variable(("sample",), "1", "SVM verdict, the same at every pitch"),
    "voltage": Variable(("sample", "gate"), "V", "window gate voltage"),
    "accuracy": Variable(("pitch",), "1", "share of samples the SVM labels right"),
    "recall": Variable(
        ("pitch",), "1", "share of the accepted samples the SVM accepts (acceptance success)"
    ),
    "rejection_success": Variable(
        ("pitch",), "1", "share of the rejected samples the SVM rejects"
    ),
    "precision": Variable(("pitch",), "1", "share of the SVM's accepted that are accepted"),
    "accepted_fraction": Variable(("pitch",), "1", "share of samples accepted at the pitch"),
    "pitch": Variable(("pitch",), "nm", "dot pitch, gates re-placed"),
    "sample": Variable(("sample",), "1", "sample index"),
    "gate": Variable(("gate",), "1", "window gate"),
}


def balanced_samples(trainset: xr.Dataset, *, label: str, n: int, seed: int) -> np.ndarray:
    """``(m, n_gate)`` window voltages (V): up to ``n`` accepted and ``n`` rejected training
    samples (``label_{label}``), drawn without replacement. Uniform samples are ~1 %
    accepted, too few to measure how the filter accepts; these are half accepted at the
    nominal pitch."""
    rng = np.random.default_rng(int(seed))
    y = trainset[f"label_{label}"].values.astype(bool)
    rows = [
        rng.choice(np.flatnonzero(side), size=min(int(n), int(side.sum())), replace=False)
        for side in (y, ~y)
    ]
    return trainset["voltage"].values[np.sort(np.concatenate(rows))]


def svm_vs_pitch(
    stack: PitchStack,
    model: VoltageFilter,
    voltages_V: ArrayLike,
    *,
    label: str,
    window_gates: Sequence[str],
    pitches_nm: Sequence[float] | None = None,
    **evaluate_kwargs: Any,
) -> xr.Dataset:
    """The SVM's verdict on window voltages against their labels at each pitch of the stack
    (its knots by default).

    Parameters
    ----------
    stack
        The design's re-placed solves.
    model
        The fitted filter (trained at the nominal pitch).
    voltages_V
        ``(n, len(window_gates))`` samples (V), e.g. :func:`balanced_samples`.
    label
        The label the SVM was trained on: ``strict``, ``paper`` or ``model``
        (``label_{label}`` of :func:`qdlib.states.trainset.evaluate_samples`).
    window_gates
        The SVM's gates, in its order.
    pitches_nm
        Pitches to label at (nm); the stack's knots by default (solves, no spline).
    **evaluate_kwargs
        The label settings of :func:`qdlib.states.trainset.evaluate_samples` (``fixed_voltages``,
        ``material``, ``window_margin_nm``, ``n0``, ``p0``, ``radius_nm``, ``mu_meV``,
        ``min_barrier_meV``, ``hubbard``).

    Returns
    -------
    xarray.Dataset
        ``label`` (pitch, sample), ``predicted`` (sample), ``voltage`` (sample, gate) and per
        pitch ``accuracy``, ``recall`` (acceptance success), ``rejection_success``,
        ``precision`` (NaN where undefined) and ``accepted_fraction``; attributes ``label``,
        ``nominal_pitch_nm``.
    """
    if tuple(model.gates_) != tuple(window_gates):
        raise ValueError(f"the SVM was trained on {list(model.gates_)}, not {list(window_gates)}")
    pitches = stack.pitches_nm if pitches_nm is None else np.asarray(pitches_nm, dtype=float)
    Z = np.asarray(voltages_V, dtype=float)
    predicted = model.predict(Z, gates=list(window_gates)).astype(np.int8)
    labels = np.empty((pitches.size, len(Z)), dtype=np.int8)
    for p, a in enumerate(pitches):
        unit, centres = stack.at(float(a))
        ds = evaluate_samples(unit, Z, window_gates=window_gates, centres_nm=centres,
                              **evaluate_kwargs)
        labels[p] = ds[f"label_{label}"].values
    y, yhat = labels.astype(bool), predicted.astype(bool)[None, :]
    data: Mapping[str, Any] = {
        "label": labels,
        "predicted": predicted,
        "voltage": Z,
        "accuracy": (y == yhat).mean(axis=1),
        "recall": _share(y & yhat, y),
        "rejection_success": _share(~y & ~yhat, ~y),
        "precision": _share(y & yhat, np.broadcast_to(yhat, y.shape)),
        "accepted_fraction": y.mean(axis=1),
        "pitch": pitches,
        "sample": np.arange(len(Z)),
        "gate": list(window_gates),
    }
    attrs = {"label": label, "nominal_pitch_nm": stack.nominal_pitch_nm}
    return build_dataset(_VARIABLES, data, attrs=attrs)


def _share(hits: np.ndarray, of: np.ndarray) -> np.ndarray:
    """``hits.sum / of.sum`` per pitch (rows), NaN where ``of`` is empty."""
    n = of.sum(axis=1)
    return np.where(n > 0, hits.sum(axis=1) / np.maximum(n, 1), np.nan)
