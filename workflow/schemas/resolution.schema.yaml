$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  The resolution check (config/resolution.yaml): study points run at several sphere radii with one
  profile (case keys, validated by the solver's case schema when the DAG is built).
type: object
additionalProperties: false
required: [points, radii, steps_per_shear_time_at_a3, profile]
properties:
  points:
    description: study points [agglomerate, phi, h_over_H]
    type: array
    minItems: 1
    items:
      type: array
      prefixItems: [{enum: [sphere, doublet, triplet, quadruplet]}, {type: number}, {type: number}]
      minItems: 3
      maxItems: 3
  radii:
    description: sphere radii a in lattice units (H = a / a_over_H)
    type: array
    minItems: 2
    items: {type: number, exclusiveMinimum: 0, maximum: 64}
  steps_per_shear_time_at_a3:
    description: steps per 1/gamma_w at a = 3, scaled with a (the same Mach number at every radius)
    type: number
    exclusiveMinimum: 0
  profile:
    description: case keys shared by every run (the whole profile; nothing comes from config/config.yaml)
    type: object
  replicas:
    description: independent runs of every point at every radius (seeds profile.seed .. profile.seed + R - 1)
    type: integer
    minimum: 1
    default: 1
  only_at:
    description: radii that run only some of the points (radius -> points of `points`), for cost
    type: object
    default: {}
    additionalProperties:
      type: array
      minItems: 1
      items:
        type: array
        prefixItems: [{enum: [sphere, doublet, triplet, quadruplet]}, {type: number}, {type: number}]
        minItems: 3
        maxItems: 3
  threads:
    description: numba threads of each solver job
    type: integer
    minimum: 1
    default: 1
