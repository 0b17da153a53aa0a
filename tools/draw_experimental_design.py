"""Draw config/designs/experimental.png: a lithography-style double-dot layout.

Drawn for qdlib (it is NOT the micrograph of the paper's device, which we do not have), with
the paper's gate count: 2 plungers, 5 barriers, 4 accumulation gates. 2 nm per pixel,
700 x 600 nm, image centre at (0, 0), dots at x = -50 and +50 nm. Run from the project root:

    python tools/draw_experimental_design.py
"""

from pathlib import Path

from PIL import Image, ImageDraw

PIXEL_NM = 2.0
WIDTH_NM, HEIGHT_NM = 700.0, 600.0

# (name, colour, list of shapes); a shape is ("poly", [(x, y), ...]) or ("disc", (x, y), r).
GATES = [
    ("B0", "#4daf4a", [("poly", [(-108, -300), (-92, -300), (-92, 25), (-108, 25)])]),
    (
        "P0",
        "#e41a1c",
        [("poly", [(-62, 300), (-38, 300), (-38, 20), (-62, 20)]), ("disc", (-50, 2), 28)],
    ),
    ("B1", "#984ea3", [("poly", [(-8, -300), (8, -300), (8, 25), (-8, 25)])]),
    (
        "P1",
        "#377eb8",
        [("poly", [(38, 300), (62, 300), (62, 20), (38, 20)]), ("disc", (50, 2), 28)],
    ),
    ("B2", "#ff7f00", [("poly", [(92, -300), (108, -300), (108, 25), (92, 25)])]),
    ("B3", "#ffff33", [("poly", [(-158, 300), (-142, 300), (-142, -20), (-158, -20)])]),
    ("B4", "#a65628", [("poly", [(142, 300), (158, 300), (158, -20), (142, -20)])]),
    (
        "A0",
        "#f781bf",
        [("poly", [(-350, -45), (-200, -45), (-172, -30), (-172, 30), (-200, 45), (-350, 45)])],
    ),
    (
        "A1",
        "#999999",
        [("poly", [(350, -45), (200, -45), (172, -30), (172, 30), (200, 45), (350, 45)])],
    ),
    (
        "A2",
        "#66c2a5",
        [("poly", [(-350, -300), (-130, -300), (-130, -90), (-200, -70), (-350, -70)])],
    ),
    ("A3", "#fc8d62", [("poly", [(350, -300), (130, -300), (130, -90), (200, -70), (350, -70)])]),
]


def to_px(x_nm: float, y_nm: float) -> tuple[float, float]:
    """nm (y up, origin at the image centre) -> pixel (col, row), row 0 at the top."""
    return ((x_nm + WIDTH_NM / 2) / PIXEL_NM, (HEIGHT_NM / 2 - y_nm) / PIXEL_NM)


def main() -> None:
    size = (round(WIDTH_NM / PIXEL_NM), round(HEIGHT_NM / PIXEL_NM))
    img = Image.new("RGB", size, "#000000")
    draw = ImageDraw.Draw(img)
    for _, colour, shapes in GATES:
        for shape in shapes:
            if shape[0] == "poly":
                draw.polygon([to_px(*p) for p in shape[1]], fill=colour)
            else:
                (cx, cy), r = shape[1], shape[2]
                (c0, r0), (c1, r1) = to_px(cx - r, cy + r), to_px(cx + r, cy - r)
                draw.ellipse([c0, r0, c1, r1], fill=colour)
    out = Path("config/designs/experimental.png")
    img.save(out)
    print(f"wrote {out} ({size[0]} x {size[1]} px)")


if __name__ == "__main__":
    main()
