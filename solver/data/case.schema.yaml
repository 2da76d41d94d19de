$schema: "https://json-schema.org/draft/2020-12/schema"
title: aggloforce case
description: >
  One case of the study. Every field has a default equal to the seed paper's value; lengths are
  in units of the channel width H or the sphere radius a, times in units of 1/gamma_w (the wall
  shear time), except `resolution`, which is in lattice units.
type: object
additionalProperties: false
properties:
  scene:
    description: what is simulated; `channel` is the seed's geometry
    enum: [channel, couette, periodic_box, granular_box]
    default: channel
  agglomerate:
    description: type of the agglomerates (`none` runs single-phase flow)
    enum: [none, sphere, doublet, triplet, quadruplet]
    default: none
  phi:
    description: solids volume fraction of the fluid domain
    type: number
    minimum: 0
    maximum: 0.3
    default: 0.062
  h_over_H:
    description: contraction ridge height over channel width (0 = uniform channel)
    type: number
    minimum: 0
    exclusiveMaximum: 0.5
    default: 0.0
  w_over_L:
    description: streamwise width of the ridge over channel length
    type: number
    exclusiveMinimum: 0
    exclusiveMaximum: 1
    default: 0.1
  contraction:
    description: ridge on the z = 0 wall only (one-sided) or on both z walls (symmetric)
    enum: [one-sided, symmetric]
    default: one-sided
  Re_w:
    description: wall Reynolds number u_tau H / nu (eq. 1 of the seed)
    type: number
    exclusiveMinimum: 0
    maximum: 1000
    default: 2.6
  a_over_H:
    description: sphere radius over channel width
    type: number
    exclusiveMinimum: 0
    exclusiveMaximum: 0.5
    default: 0.05
  L_over_H:
    description: channel length over width
    type: number
    exclusiveMinimum: 0
    maximum: 100
    default: 2.0
  density_ratio:
    description: solid over fluid density rho_s / rho
    type: number
    exclusiveMinimum: 0
    maximum: 1000
    default: 2.5
  resolution:
    description: lattice resolution
    type: object
    additionalProperties: false
    default: {}
    properties:
      a:
        description: sphere (hydrodynamic) radius in lattice units; sets H = a / a_over_H
        type: number
        exclusiveMinimum: 0
        maximum: 64
        default: 6
      steps_per_shear_time:
        description: time steps per 1/gamma_w (ignored when `mach` is given)
        type: number
        exclusiveMinimum: 0
        default: 1320
      mach:
        description: expected peak Mach number of the empty channel; sets steps_per_shear_time
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 0.3
        default: null
  mach_cap:
    description: largest expected and measured peak Mach number allowed
    type: number
    exclusiveMinimum: 0
    maximum: 0.3
    default: 0.1
  precision:
    description: floating-point type of the populations
    enum: [float32, float64]
    default: float32
  collision:
    description: collision operator
    type: object
    additionalProperties: false
    default: {}
    properties:
      model:
        description: two-relaxation-time (default) or BGK (for comparison)
        enum: [trt, bgk]
        default: trt
      magic:
        description: TRT magic parameter Lambda (3/16 puts bounce-back walls half-way)
        type: number
        exclusiveMinimum: 0
        maximum: 1
        default: 0.1875
  time:
    description: run length in units of 1/gamma_w
    type: object
    additionalProperties: false
    default: {}
    properties:
      spinup:
        description: start-up period before statistics are collected
        type: number
        minimum: 0
        default: 50
      stats:
        description: period over which statistics are collected
        type: number
        minimum: 0
        default: 150
  sampling:
    description: output intervals in units of 1/gamma_w
    type: object
    additionalProperties: false
    default: {}
    properties:
      every:
        description: interval of the time series
        type: number
        exclusiveMinimum: 0
        default: 0.05
      snapshots:
        description: times (t*) of the field snapshots on the centre plane y = H/2
        type: array
        items: {type: number, minimum: 0}
        default: []
  initial_flow:
    description: start from rest (the seed) or from the developed single-phase flow
    enum: [rest, developed]
    default: rest
  checkpoint:
    description: checkpointing
    type: object
    additionalProperties: false
    default: {}
    properties:
      wall_interval:
        description: wall-clock seconds between checkpoints
        type: number
        exclusiveMinimum: 0
        default: 600
  seed:
    description: seed of the random number generator (initial packing)
    type: integer
    minimum: 0
    default: 1
