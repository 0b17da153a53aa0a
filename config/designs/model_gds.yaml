# Legend of model.gds: the model design (kind: model, schema defaults) as a GDSII
# layout, written with this file by tools/make_gds.py. One layer per gate; the file
# also has one cell and one text label per gate, named like the gate.
top_cell: MODEL                # the cell holding the device
origin_nm: [-300.0, -200.0]   # where the layout's (0, 0) lies in the simulation frame (nm)
dot_centres_nm: [[-52.5, 0.0], [52.5, 0.0]]
gates:                        # name: polygons (layer [, datatype], cell or label), role
  B0: {layer: 1, role: barrier}
  P0: {layer: 2, role: plunger}
  B1: {layer: 3, role: barrier}
  P1: {layer: 4, role: plunger}
  B2: {layer: 5, role: barrier}
