$schema: "https://json-schema.org/draft/2020-12/schema"
description: The speed-against-error study (config/speed_vs_error.yaml)
type: object
additionalProperties: false
required: [variant, variants]
$defs:
  problem:
    type: object
    additionalProperties: false
    properties:
      base: {type: object}
      vary:
        type: object
        additionalProperties: {type: array, minItems: 1}
  variant:
    type: object
    additionalProperties: false
    properties:
      duct: {$ref: "#/$defs/problem"}
      ridge: {$ref: "#/$defs/problem"}
      sc_drag: {$ref: "#/$defs/problem"}
      doublet_shear: {$ref: "#/$defs/problem"}
      approach: {$ref: "#/$defs/problem"}
      multiphase: {$ref: "#/$defs/problem"}
properties:
  variant: {enum: [quick, full]}
  variants:
    type: object
    additionalProperties: false
    required: [quick, full]
    properties:
      quick: {$ref: "#/$defs/variant"}
      full: {$ref: "#/$defs/variant"}
