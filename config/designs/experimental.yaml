# Legend of experimental.png: a lithography-style double-dot layout drawn for qdlib with the
# paper's gate count (2 plungers, 5 barriers, 4 accumulation gates). It is NOT the micrograph
# of the paper's device. Redraw it with tools/draw_experimental_design.py.
mode: colour            # colour: one colour a gate; threshold: grey image + seed points
pixel_size_nm: 2.0      # size of one pixel (nm)
centre_nm: [0.0, 0.0]   # position (x, y) of the image centre in the simulation frame (nm)
background: "#000000"   # colour of bare surface
colour_tolerance: 0     # max per-channel difference for a pixel to match a colour (0..255)
dot_centres_nm: [[-52.0, 0.0], [52.0, 0.0]]   # nominal dot centres under the plunger pads
gates:                  # name: colour and role (plunger, barrier, accumulation, screening)
  B0: {colour: "#4daf4a", role: barrier}
  P0: {colour: "#e41a1c", role: plunger}
  B1: {colour: "#984ea3", role: barrier}
  P1: {colour: "#377eb8", role: plunger}
  B2: {colour: "#ff7f00", role: barrier}
  B3: {colour: "#ffff33", role: barrier}
  B4: {colour: "#a65628", role: barrier}
  A0: {colour: "#f781bf", role: accumulation}
  A1: {colour: "#999999", role: accumulation}
  A2: {colour: "#66c2a5", role: accumulation}
  A3: {colour: "#fc8d62", role: accumulation}
