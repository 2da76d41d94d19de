$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  The breakage study (config/breakage.yaml): study points run with finite bond strengths, one
  profile (case keys, validated by the solver's case schema when the DAG is built).
type: object
additionalProperties: false
required: [points, strengths, profile]
properties:
  points:
    description: study points [agglomerate, phi, h_over_H]
    type: array
    minItems: 1
    items:
      type: array
      prefixItems: [{enum: [doublet, triplet, quadruplet]}, {type: number}, {type: number}]
      minItems: 3
      maxItems: 3
  mode:
    description: which bond strength is finite in every case (the others stay unbreakable)
    enum: [tensile, compressive]
    default: tensile
  strengths:
    description: >
      bond strengths per agglomerate, units mu gamma_w a^2 (the unit of F_n*); one case per point
      and strength of its agglomerate
    type: object
    additionalProperties: false
    minProperties: 1
    properties:
      doublet: {$ref: "#/$defs/strengths"}
      triplet: {$ref: "#/$defs/strengths"}
      quadruplet: {$ref: "#/$defs/strengths"}
  profile:
    description: case keys shared by every run (the whole profile; nothing comes from config/config.yaml)
    type: object
  threads:
    description: numba threads of each solver job
    type: integer
    minimum: 1
    default: 1
$defs:
  strengths:
    type: array
    minItems: 1
    uniqueItems: true
    items: {type: number, exclusiveMinimum: 0, maximum: 1000}
