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
  backend:
    description: >
      where the fluid runs: `cpu` (numba, the default) or `cuda` (one NVIDIA GPU through numba-cuda,
      `pip install -e ".[cuda]"`; the immersed boundaries stay on the host); `python -m solver run
      --backend` overrides it; checkpoints of either backend resume on the other
    enum: [cpu, cuda]
    default: cpu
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
      trace_agglomerates:
        description: >
          number of agglomerates (the first ones, by index) whose contacts' F_n* is recorded as a
          trace every `trace_every` steps over the whole run (seed, Fig. 5)
        type: integer
        minimum: 0
        default: 1
      trace_every:
        description: interval of the F_n* trace in time steps (1 resolves every collision spike)
        type: integer
        minimum: 1
        default: 1
  statistics:
    description: statistics of F_n* accumulated at every time step after the spin-up
    type: object
    additionalProperties: false
    default: {}
    properties:
      thresholds:
        description: >
          F_n* thresholds (units mu gamma_w a^2) of the first-passage and crossing counts
          (breakage outlook); default 10^(k/20), k = 0..60 (1 to 1000)
        type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 1
        default: [1.0, 1.122, 1.259, 1.413, 1.585, 1.778, 1.995, 2.239, 2.512, 2.818, 3.162, 3.548, 3.981, 4.467, 5.012, 5.623, 6.31, 7.079, 7.943, 8.913, 10.0, 11.22, 12.59, 14.13, 15.85, 17.78, 19.95, 22.39, 25.12, 28.18, 31.62, 35.48, 39.81, 44.67, 50.12, 56.23, 63.1, 70.79, 79.43, 89.13, 100.0, 112.2, 125.9, 141.3, 158.5, 177.8, 199.5, 223.9, 251.2, 281.8, 316.2, 354.8, 398.1, 446.7, 501.2, 562.3, 631.0, 707.9, 794.3, 891.3, 1000.0]
      block:
        description: >
          length (units 1/gamma_w) of the time blocks of the statistics window in which the F_n*
          statistics and collisions are also accumulated, the unit of the batch-means confidence
          intervals (the analysis merges consecutive blocks into batches longer than the integral
          time of F_n*)
        type: number
        exclusiveMinimum: 0
        default: 1.0
  initial_flow:
    description: start from rest (the seed) or from the developed single-phase flow
    enum: [rest, developed]
    default: rest
  initial_agglomerate_motion:
    description: >
      channel scene: each agglomerate starts with the initial flow's velocity and rotation (half
      its vorticity) at its centre (`flow`; at rest when `initial_flow` is rest), or at rest
      (`rest`: an impulsive start in a developed flow)
    enum: [flow, rest]
    default: flow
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
      keep:
        description: keep the checkpoint of a finished case (by default it is removed at the end)
        type: boolean
        default: false
  seed:
    description: seed of the random number generator (initial packing)
    type: integer
    minimum: 0
    default: 1
  box_over_a:
    description: >
      box size in units of a for the validation scenes: [Lx, Ly, Lz] for couette and
      granular_box, one number (cube side) for periodic_box; default per scene
    oneOf:
      - {type: number, exclusiveMinimum: 2}
      - {type: array, items: {type: number, exclusiveMinimum: 2}, minItems: 3, maxItems: 3}
  Re_p:
    description: particle Reynolds number gamma a^2 / nu of the couette scene
    type: number
    exclusiveMinimum: 0
    maximum: 10
    default: 0.017
  initial_axis:
    description: >
      couette scene: initial body axis of the agglomerate (doublet axis, triplet plane normal,
      quadruplet apex direction) as a vector (x flow, z gradient)
    type: array
    items: {type: number}
    minItems: 3
    maxItems: 3
    default: [1.0, 0.0, 1.0]
  hold_fixed:
    description: "periodic_box scene: hold the sphere fixed (drag measurement) or let it move"
    type: boolean
    default: true
  n_agglomerates:
    description: "granular_box scene: number of (single-sphere) agglomerates"
    type: integer
    minimum: 1
    maximum: 100000
    default: 40
  u_rms_over_utau:
    description: "granular_box scene: rms initial velocity in units of u_tau"
    type: number
    exclusiveMinimum: 0
    maximum: 100
    default: 1.0
  ibm:
    description: immersed-boundary forcing of the spheres
    type: object
    additionalProperties: false
    default: {}
    properties:
      n_iter:
        description: multi-direct forcing iterations per time step
        type: integer
        minimum: 1
        maximum: 20
        default: 3
      kernel:
        description: regularised delta function
        enum: [roma3, peskin4]
        default: roma3
      retraction:
        description: markers placed this far (lattice units) inside the input radius
        type: number
        minimum: 0
        maximum: 1
        default: 0.3
      calibrated:
        description: choose the input radius from the shipped hydrodynamic-radius calibration
        type: boolean
        default: true
      inner:
        description: >
          the fluid inside the spheres (solver/ibm/ibm.py): lattice = its momentum taken from the
          lattice over the inner cells (stable at any density ratio); rigid = assumed to move
          with the sphere (no inner cells: cheaper; needs density_ratio >= 1.2)
        enum: [lattice, rigid]
        default: lattice
  bonds:
    description: >
      strengths of the bonds (contact points) of the agglomerates (solver/particles/bonds.py): a
      bond fails, irreversibly, in the step whose load (eqs 3-4 and the Appendix split) exceeds a
      limit, and the agglomerate breaks into rigid fragments; active in the statistics window
      (from the end of the spin-up); .inf = no limit (the default: unbreakable, the seed)
    type: object
    additionalProperties: false
    properties:
      tensile:
        description: tensile normal force limit F_n* (units mu gamma_w a^2, the unit of F_n*)
        type: number
        exclusiveMinimum: 0
        x-allow-infinity: true
      compressive:
        description: compressive normal force limit -F_n* (units mu gamma_w a^2)
        type: number
        exclusiveMinimum: 0
        x-allow-infinity: true
      tangential:
        description: limit on the tangential (shear) contact force (units mu gamma_w a^2)
        type: number
        exclusiveMinimum: 0
        x-allow-infinity: true
      moment:
        description: limit on the bending and twisting couple at the contact (units mu gamma_w a^3)
        type: number
        exclusiveMinimum: 0
        x-allow-infinity: true
  interactions:
    description: short-range interactions between spheres and with walls (Appendix of the seed)
    type: object
    additionalProperties: false
    default: {}
    properties:
      lubrication:
        description: radial sphere-sphere lubrication correction (eqs A2/A3)
        type: boolean
        default: true
      lubrication_wall:
        description: sphere-wall lubrication correction (C = 6 pi)
        type: boolean
        default: false
      prefactor:
        description: >-
          sphere-sphere lubrication law: eq. A3 with the classical prefactor 3 pi / 2 or the seed's
          printed 3 pi, or calibrated (3 pi mu a (lambda_exact - lambda_IBM) for s < 0.5 a, the exact
          two-sphere law minus the resolved resistance of the immersed boundaries, tabulated in
          solver/particles/data/lubrication_calibration.csv for radii 3 to 6 lattice units; s0_over_a
          does not apply to it)
        enum: [classical, seed, calibrated]
        default: classical
      s0_over_a:
        description: lubrication cut-off gap over a
        type: number
        exclusiveMinimum: 0
        maximum: 2
        default: 0.2
      delta_over_a:
        description: lubrication saturation gap over a
        type: number
        exclusiveMinimum: 0
        maximum: 0.1
        default: 0.0002
      soft_sphere:
        description: soft-sphere repulsion between spheres (eq. A4)
        type: boolean
        default: true
      soft_sphere_wall:
        description: soft-sphere repulsion from walls and ridge
        type: boolean
        default: true
      delta0_over_a:
        description: sphere-sphere spring range over a
        type: number
        exclusiveMinimum: 0
        maximum: 0.5
        default: 0.015
      delta0_wall_over_a:
        description: sphere-wall spring range over a
        type: number
        exclusiveMinimum: 0
        maximum: 0.5
        default: 0.0075
      stiffness_factor:
        description: >
          spring work from s = delta0 to 0 over the kinetic energy m0 u_tau^2 / 2; the seed's 0.75
          keeps a head-on contact at u_tau below 0.01 a overlap, solver.scenes.granular.stiffness_factor_for
          gives the value that does so for a chosen share of a Maxwellian gas's contacts
        type: number
        exclusiveMinimum: 0
        maximum: 1000
        default: 0.75
      steps_per_contact:
        description: particle sub-steps per sphere-sphere contact half period (sets the sub-stepping)
        type: integer
        minimum: 4
        maximum: 1000
        default: 20
