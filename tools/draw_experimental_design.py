"""Draw config/designs/experimental.png: a lithography-style double-dot layout.

Drawn for qdlib (it is NOT the micrograph of the paper's device, which we do not have), with
the paper's gate count: 2 plungers, 5 barriers, 4 accumulation gates. 2 nm per pixel,
700 x 600 nm, image centre at (0, 0), dots at x = -52 and +52 nm. Run from the project root:

    python tools/draw_experimental_design.py
"""

from pathlib import Path

from PIL import Image, ImageDraw

PIXEL_NM = 2.0
WIDTH_NM, HEIGHT_NM = 700.0, 600.0

# (name, colour, list of shapes); a shape is ("poly", [(x, y), ...]) or ("disc", (x, y), r).
GATES = [
    # Tunnel barriers: B0 and B2 run the full height (dot-reservoir barriers), B1 from below.
    ("B0", "#4daf4a", [("poly", [(-112, -300), (-96, -300), (-96, 300), (-112, 300)])]),
    (
        "P0",
        "#e41a1c",
        [("poly", [(-57, 300), (-47, 300), (-47, 28), (-57, 28)]), ("disc", (-52, 0), 32)],
    ),
    ("B1", "#984ea3", [("poly", [(-8, -300), (8, -300), (8, 40), (-8, 40)])]),
    (
        "P1",
        "#377eb8",
        [("poly", [(47, 300), (57, 300), (57, 28), (47, 28)]), ("disc", (52, 0), 32)],
    ),
    ("B2", "#ff7f00", [("poly", [(96, -300), (112, -300), (112, 300), (96, 300)])]),
    # Lead barriers: deplete the 2DEG between the plunger leads, above the dots.
    ("B3", "#ffff33", [("poly", [(-40, 300), (-20, 300), (-20, 48), (-40, 48)])]),
    ("B4", "#a65628", [("poly", [(20, 300), (40, 300), (40, 48), (20, 48)])]),
    # Accumulation gates: two per reservoir.
    (
        "A0",
        "#f781bf",
        [("poly", [(-350, -45), (-150, -45), (-126, -30), (-126, 30), (-150, 45), (-350, 45)])],
    ),
    (
        "A1",
        "#999999",
        [("poly", [(350, -45), (150, -45), (126, -30), (126, 30), (150, 45), (350, 45)])],
    ),
    (
        "A2",
        "#66c2a5",
        [("poly", [(-350, -300), (-126, -300), (-126, -90), (-160, -70), (-350, -70)])],
    ),
    ("A3", "#fc8d62", [("poly", [(350, -300), (126, -300), (126, -90), (160, -70), (350, -70)])]),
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
