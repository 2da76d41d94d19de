# Software of every rule (the project's own package is installed from the repository root).
channels: [conda-forge]
dependencies:
  - python>=3.11
  - numpy>=1.26
  - numba>=0.59
  - xarray>=2023.1
  - netcdf4>=1.6
  - matplotlib>=3.7
  - pandas>=2
  - scipy>=1.12
  - pyyaml>=6
  - jsonschema>=4
  - tqdm>=4.60
  - pip
  - pip: ["-e ../.."]
