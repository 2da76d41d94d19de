$schema: "https://json-schema.org/draft/2020-12/schema"
description: workflow configuration (which cases to run)
type: object
additionalProperties: false
properties:
  cases:
    description: names of case files (without .yaml) in case_dir
    type: array
    items: {type: string, pattern: "^[A-Za-z0-9_.-]+$"}
    minItems: 1
  case_dir:
    description: folder of the case YAML files, relative to the workflow root
    type: string
    default: config/cases
  threads_per_case:
    description: numba threads of each solver job
    type: integer
    minimum: 1
    default: 2
required: [cases]
