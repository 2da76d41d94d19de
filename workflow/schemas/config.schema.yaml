$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  Workflow configuration: the study axes, the case profile shared by every study point, per-axis
  overrides, extra single cases, figure panels and the breakage outlook. Case keys (under
  `profile` and `overrides`) are validated by the solver's case schema when the DAG is built.
type: object
additionalProperties: false
$defs:
  point:
    description: one study point, [agglomerate, phi, h_over_H]
    type: array
    prefixItems: [{type: string}, {type: number}, {type: number}]
    minItems: 3
    maxItems: 3
  points:
    type: array
    items: {$ref: "#/$defs/point"}
  range:
    description: "[low, high] of |F_n*| in units of mu gamma_w a^2"
    type: array
    items: {type: number, exclusiveMinimum: 0}
    minItems: 2
    maxItems: 2
  per_value:
    description: "axis value -> override block (case keys, and optionally threads)"
    type: object
    additionalProperties: {type: object}
properties:
  study:
    description: the axes of the parameter study; one case per point of their product
    type: object
    additionalProperties: false
    properties:
      agglomerate:
        type: array
        items: {type: string}
        uniqueItems: true
      phi:
        type: array
        items: {type: number}
        uniqueItems: true
      h_over_H:
        type: array
        items: {type: number}
        uniqueItems: true
    required: [agglomerate, phi, h_over_H]
  profile:
    description: case keys shared by every study point (solver/data/case.schema.yaml)
    type: object
    default: {}
  overrides:
    description: per axis value, deep-merged into the profile
    type: object
    additionalProperties: false
    default: {}
    properties:
      agglomerate: {$ref: "#/$defs/per_value"}
      phi: {$ref: "#/$defs/per_value"}
      h_over_H: {$ref: "#/$defs/per_value"}
  replicas:
    description: >
      independent runs of every study point (R solver jobs, seeds profile.seed .. profile.seed + R - 1;
      replica 1 named like the point, replica k > 1 `<point>_r<k>`); the tables take every statistic's
      interval from the replicas (Student t, R - 1 degrees of freedom)
    type: integer
    minimum: 1
    default: 1
  replicas_at:
    description: >
      study points that run another number of replicas than `replicas` (where the seed makes its
      claims), each block {replicas: R, points: [[agglomerate, phi, h_over_H], ...]}; a point must lie
      on the study's axes and may be named once
    type: array
    default: []
    items:
      type: object
      additionalProperties: false
      required: [replicas, points]
      properties:
        replicas: {type: integer, minimum: 1}
        points: {$ref: "#/$defs/points"}
  threads:
    description: numba threads (and SLURM cpus_per_task) of each solver job
    type: integer
    minimum: 1
    default: 2
  cases:
    description: names of extra single case files (without .yaml) in case_dir
    type: array
    items: {type: string, pattern: "^[A-Za-z0-9_.-]+$"}
    default: []
  case_dir:
    description: folder of the extra case files, relative to the workflow root
    type: string
    default: config/cases
  figures:
    description: which study point feeds which figure panel
    type: object
    additionalProperties: false
    default: {}
    properties:
      fig5_phi: {$ref: "#/$defs/points", default: [[quadruplet, 0.093, 0.0], [quadruplet, 0.062, 0.0], [quadruplet, 0.031, 0.0]]}
      fig5_geometry: {$ref: "#/$defs/points", default: [[quadruplet, 0.062, 0.0], [quadruplet, 0.062, 0.2], [quadruplet, 0.062, 0.3]]}
      fig5_shape: {$ref: "#/$defs/points", default: [[doublet, 0.062, 0.0], [triplet, 0.062, 0.0], [quadruplet, 0.062, 0.0]]}
      flow_uniform: {$ref: "#/$defs/point", default: [quadruplet, 0.093, 0.0]}
      flow_contracted: {$ref: "#/$defs/points", default: [[quadruplet, 0.062, 0.2], [quadruplet, 0.062, 0.3]]}
  breakage:
    description: threshold ranges of the breakage outlook (no extra solver runs)
    type: object
    additionalProperties: false
    default: {}
    properties:
      tensile: {$ref: "#/$defs/range", default: [10, 100]}
      compressive: {$ref: "#/$defs/range", default: [10, 100]}
  stop_after_steps:
    description: testing only; stop every solver job after this many steps (a rerun resumes)
    type: [integer, "null"]
    minimum: 1
    default: null
  speed_vs_error_variant:
    description: which variant of config/speed_vs_error.yaml the speed_vs_error target runs (default there)
    enum: [quick, full, null]
    default: null
  speed_vs_error_file:
    description: the speed-against-error configuration (default config/speed_vs_error.yaml)
    type: [string, "null"]
    default: null
  resolution_file:
    description: the resolution check's configuration (default config/resolution.yaml)
    type: [string, "null"]
    default: null
  breakage_file:
    description: the breakage study's configuration (default config/breakage.yaml)
    type: [string, "null"]
    default: null
required: [study]
