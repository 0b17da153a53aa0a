"""Designs from a lithography image and its legend (``kind: image``).

The legend names each gate by its colour (colour-coded images) or by a seed point in a
thresholded greyscale image (connected components); :func:`image_design` rasterises the masks
into a :class:`~qdlib.layouts.gates.GateDesign` with exact pixel coverage.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage

from qdlib.layouts.gates import ROLES, GateDesign, LateralGrid, coverage_pixels
from qdlib.layouts.shapes import dot_centres


def _parse_colour(value: Any, where: str) -> np.ndarray:
    if isinstance(value, str) and value.startswith("#") and len(value) == 7:
        try:
            return np.array([int(value[i : i + 2], 16) for i in (1, 3, 5)])
        except ValueError:
            pass
    elif isinstance(value, list | tuple) and len(value) == 3:
        rgb = np.asarray(value)
        if np.all((rgb >= 0) & (rgb <= 255)) and np.all(rgb == np.round(rgb)):
            return rgb.astype(int)
    raise ValueError(f"{where}: colour {value!r} is not '#rrggbb' or [r, g, b] with 0..255")


def image_gate_masks(image: np.ndarray, legend: dict[str, Any]) -> dict[str, np.ndarray]:
    """Split a gate image into one boolean pixel mask per legend gate.

    ``legend["mode"]`` is ``"colour"`` (each gate has ``colour``; every pixel must be the
    ``background`` colour or a gate colour, within ``colour_tolerance``) or ``"threshold"``
    (pixels with grey level >= ``threshold`` are metal; each gate names a ``seed_px``
    ``[row, col]`` inside its connected component, and every component must be named).

    Raises
    ------
    ValueError
        Unknown colours, gates with no pixels, touching gates, unnamed metal.
    """
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError("gate image must be an RGB array of shape (rows, cols, 3)")
    gates = legend.get("gates") or {}
    if not gates:
        raise ValueError("image legend lists no gates")
    mode = legend.get("mode", "colour")
    if mode == "colour":
        masks = _colour_masks(image, legend, gates)
    elif mode == "threshold":
        masks = _threshold_masks(image, legend, gates)
    else:
        raise ValueError(f"image legend mode {mode!r} is not 'colour' or 'threshold'")
    for name, mask in masks.items():
        if not mask.any():
            raise ValueError(f"gate {name!r} of the legend has no pixels in the image")
    _check_not_touching(masks)
    return masks


def _colour_masks(image: np.ndarray, legend: dict, gates: dict) -> dict[str, np.ndarray]:
    tol = int(legend.get("colour_tolerance", 0))
    img = image.astype(int)

    def near(rgb: np.ndarray) -> np.ndarray:
        return np.max(np.abs(img - rgb[None, None, :]), axis=2) <= tol

    claimed = near(_parse_colour(legend.get("background", "#000000"), "legend background"))
    masks = {}
    for name, spec in gates.items():
        mask = near(_parse_colour(spec.get("colour"), f"legend gate {name!r}"))
        if (mask & claimed).any():
            raise ValueError(
                f"legend gate {name!r}: its colour is within colour_tolerance = {tol} of the "
                "background or of another gate's colour"
            )
        claimed |= mask
        masks[name] = mask
    if not claimed.all():
        rows, cols = np.nonzero(~claimed)
        colours, counts = np.unique(image[rows, cols], axis=0, return_counts=True)
        worst = np.argsort(counts)[::-1][:5]
        listed = ", ".join(
            f"#{r:02x}{g:02x}{b:02x} ({n} px)"
            for (r, g, b), n in zip(colours[worst], counts[worst], strict=True)
        )
        raise ValueError(
            f"gate image has {rows.size} pixels of colours not in the legend, first at "
            f"row {rows[0]}, col {cols[0]}: {listed}. Add them to the legend, repaint them "
            "as background, or raise colour_tolerance"
        )
    return masks


def _threshold_masks(image: np.ndarray, legend: dict, gates: dict) -> dict[str, np.ndarray]:
    grey = image.astype(float) @ np.array([0.299, 0.587, 0.114])
    metal = grey >= float(legend.get("threshold", 128))
    labels, n_components = ndimage.label(metal)
    masks, owner = {}, {}
    for name, spec in gates.items():
        seed = spec.get("seed_px")
        if not (isinstance(seed, list | tuple) and len(seed) == 2):
            raise ValueError(f"legend gate {name!r} needs seed_px: [row, col]")
        r, c = (int(v) for v in seed)
        if not (0 <= r < metal.shape[0] and 0 <= c < metal.shape[1]):
            raise ValueError(
                f"legend gate {name!r}: seed_px {seed} lies outside the image "
                f"of {metal.shape[0]} x {metal.shape[1]} pixels"
            )
        label = labels[r, c]
        if label == 0:
            raise ValueError(f"legend gate {name!r}: seed_px {seed} is on background, not metal")
        if label in owner:
            raise ValueError(
                f"gates {owner[label]!r} and {name!r} are one connected metal region: they "
                "touch in the image (separate them, or give one seed)"
            )
        owner[label] = name
        masks[name] = labels == label
    unnamed = sorted(set(range(1, n_components + 1)) - set(owner))
    if unnamed:
        r, c = np.argwhere(labels == unnamed[0])[0]
        raise ValueError(
            f"{len(unnamed)} metal region(s) of the image have no seed in the legend, the "
            f"first containing pixel row {r}, col {c}: add a gate for it or erase it"
        )
    return masks


def _check_not_touching(masks: dict[str, np.ndarray]) -> None:
    names = list(masks)
    grown = {n: ndimage.binary_dilation(m) for n, m in masks.items()}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if (grown[a] & masks[b]).any():
                r, c = np.argwhere(grown[a] & masks[b])[0]
                raise ValueError(
                    f"gates {a!r} and {b!r} touch in the image near pixel row {r}, col {c}: "
                    "gates must be separated by at least one background pixel"
                )


def image_design(grid: LateralGrid, image: np.ndarray, legend: dict[str, Any]) -> GateDesign:
    """Gate design from a lithography image (RGB array) and its legend.

    The legend gives ``pixel_size_nm``, the image ``centre_nm`` (default ``[0, 0]``), the
    mode and the gates with their ``role``; optional ``dot_centres_nm`` (else the plunger
    centroids). The image must cover the whole grid.
    """
    pixel_nm = float(legend.get("pixel_size_nm", 0))
    if not pixel_nm > 0:
        raise ValueError("image legend needs pixel_size_nm > 0")
    centre = [float(v) for v in legend.get("centre_nm", (0.0, 0.0))]
    rows, cols = image.shape[:2]
    half_w, half_h = cols * pixel_nm / 2, rows * pixel_nm / 2
    img_x = (centre[0] - half_w, centre[0] + half_w)
    img_y = (centre[1] - half_h, centre[1] + half_h)
    grid_x = (grid.x_nm[0], grid.x_nm[-1])
    grid_y = (grid.y_nm[0], grid.y_nm[-1])
    tol = 1e-9 * max(half_w, half_h)
    if (
        grid_x[0] < img_x[0] - tol
        or grid_x[1] > img_x[1] + tol
        or grid_y[0] < img_y[0] - tol
        or grid_y[1] > img_y[1] + tol
    ):
        raise ValueError(
            f"gate image ({cols} x {rows} px at {pixel_nm} nm) covers x in "
            f"[{img_x[0]:.1f}, {img_x[1]:.1f}] and y in [{img_y[0]:.1f}, {img_y[1]:.1f}] nm, "
            f"but the grid spans x in [{grid_x[0]:.1f}, {grid_x[1]:.1f}] and y in "
            f"[{grid_y[0]:.1f}, {grid_y[1]:.1f}] nm: enlarge the image, change "
            "pixel_size_nm, or shrink grid.size_nm"
        )
    masks = image_gate_masks(image, legend)
    names = tuple(masks)
    roles = []
    for name in names:
        role = legend["gates"][name].get("role")
        if role not in ROLES:
            raise ValueError(f"legend gate {name!r}: role {role!r} is not one of {ROLES}")
        roles.append(role)
    coverage = np.asarray(
        [coverage_pixels(grid, masks[n], pixel_nm=pixel_nm, centre_nm=centre) for n in names]
    )
    centres = dot_centres(grid, coverage, roles, legend.get("dot_centres_nm"))
    return GateDesign(
        names=names, roles=tuple(roles), coverage=coverage, dot_centres_nm=centres, grid=grid
    )
