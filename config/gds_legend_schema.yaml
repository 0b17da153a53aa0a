$schema: "https://json-schema.org/draft/2020-12/schema"
title: qdlib GDSII legend
description: >
  The YAML legend of a GDSII layout (designs.*.legend of a gds design): which polygons are
  which gate, and where the layout lies in the simulation frame. Checked by `qdlib validate`
  and before any workflow job. The layout's unit (the file's user unit) is converted to nm.
type: object
additionalProperties: false
required: [gates]

$defs:
  vector2:
    type: array
    items: {type: number}
    minItems: 2
    maxItems: 2
  gds_number:
    type: integer
    minimum: 0
    maximum: 65535

properties:
  top_cell:
    type: string
    description: The cell holding the device (default the layout's only top-level cell).
  origin_nm:
    $ref: "#/$defs/vector2"
    description: Position (x, y) in the simulation frame (nm) of the layout's (0, 0); default [0, 0].
  crop_to_grid:
    type: boolean
    description: >
      Cut the layout at the grid's box, as an image is (leads to bond pads may run out of
      it); default false: every gate must lie inside the grid.
  dot_centres_nm:
    type: array
    minItems: 1
    items: {$ref: "#/$defs/vector2"}
    description: >
      Dot centres (x, y) in the simulation frame (nm), at most one per plunger; default the
      plunger centroids.
  gates:
    type: object
    minProperties: 1
    description: Gates by name, in canonical order.
    propertyNames: {pattern: "^[A-Za-z][A-Za-z0-9_]*$"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [role]
      properties:
        role: {enum: [plunger, barrier, accumulation, screening]}
        layer:
          $ref: "#/$defs/gds_number"
          description: "GDSII layer of the gate's polygons (with cell or label: a filter)."
        datatype:
          $ref: "#/$defs/gds_number"
          description: "GDSII datatype of the gate's polygons (default: any)."
        cell:
          type: string
          description: "Cell whose polygons, wherever the top cell places it, are the gate."
        label:
          type: string
          description: "Text of the label(s) on the gate's polygons."
      dependentRequired:
        datatype: [layer]
      not: {required: [cell, label], description: "a gate is named by a cell or by a label, not both"}
      anyOf:
        - {required: [layer], description: "a gate needs a layer, a cell or a label"}
        - {required: [cell], description: "a gate needs a layer, a cell or a label"}
        - {required: [label], description: "a gate needs a layer, a cell or a label"}
