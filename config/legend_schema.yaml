$schema: "https://json-schema.org/draft/2020-12/schema"
title: qdlib image legend
description: >
  The YAML legend of a gate image (designs.*.legend): how its pixels map onto nm and which
  pixels are which gate. Checked by `qdlib validate` and before any workflow job.
type: object
additionalProperties: false
required: [pixel_size_nm, gates]

$defs:
  vector2:
    type: array
    items: {type: number}
    minItems: 2
    maxItems: 2
  colour:
    description: "'#rrggbb' or [r, g, b] with 0..255."
    oneOf:
      - {type: string, pattern: "^#[0-9A-Fa-f]{6}$"}
      - type: array
        items: {type: integer, minimum: 0, maximum: 255}
        minItems: 3
        maxItems: 3

properties:
  mode:
    enum: [colour, threshold]
    description: "colour: one colour a gate; threshold: grey image + one seed point a gate."
  pixel_size_nm:
    type: number
    exclusiveMinimum: 0
    description: Size of one pixel (nm).
  centre_nm:
    $ref: "#/$defs/vector2"
    description: Position (x, y) of the image centre in the simulation frame (nm).
  background:
    $ref: "#/$defs/colour"
    description: "colour mode: colour of bare surface (default #000000)."
  colour_tolerance:
    type: integer
    minimum: 0
    maximum: 255
    description: "colour mode: largest per-channel difference of a matching pixel."
  threshold:
    type: number
    minimum: 0
    maximum: 255
    description: "threshold mode: grey level (0..255) from which a pixel is metal (default 128)."
  dot_centres_nm:
    type: array
    minItems: 1
    items: {$ref: "#/$defs/vector2"}
    description: Dot centres (x, y) in nm, at most one per plunger; default the plunger centroids.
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
        colour: {$ref: "#/$defs/colour", description: "colour mode: the gate's colour."}
        seed_px:
          type: array
          items: {type: integer, minimum: 0}
          minItems: 2
          maxItems: 2
          description: "threshold mode: [row, col] of a pixel inside the gate."

allOf:
  - if: {properties: {mode: {const: threshold}}, required: [mode]}
    then: {properties: {gates: {additionalProperties: {required: [seed_px]}}}}
    else: {properties: {gates: {additionalProperties: {required: [colour]}}}}
