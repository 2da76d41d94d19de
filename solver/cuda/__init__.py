"""The GPU backend (numba-cuda): the fluid resident on one device (``fluid.DeviceFluid``, kernels in
``kernels.py``), and the backend choice of a case (``backend: cpu | cuda``).

``cpu`` is the present solver, bitwise; ``cuda`` needs numba-cuda (the optional extra,
``pip install -e ".[cuda]"``) and an NVIDIA GPU with its driver, or numba's CUDA simulator
(``NUMBA_ENABLE_CUDASIM=1`` set before numba is imported; it runs a thread at a time, for tests on
tiny grids). :func:`available` says which, or raises :class:`BackendError` with what is missing,
before any compute; :func:`make_fluid` builds the fluid of a backend and :func:`make_ibm` its
immersed boundaries (on the device with the fluid: ``coupling.DeviceIBM``); :func:`placement`
says what runs where. Nothing here imports ``numba.cuda`` before it is asked for the ``cuda``
backend.
"""
import numpy as np

BACKENDS = ("cpu", "cuda")


class BackendError(RuntimeError):
    """The chosen backend cannot run on this machine."""


def _cuda_module():
    """``numba.cuda`` with the simulator switch as the environment sets it now."""
    import os
    from numba.core import config
    if os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0") and not config.ENABLE_CUDASIM:
        config.reload_config()  # numba was imported before the variable was set
    try:
        from numba import cuda
    except ImportError as err:
        raise BackendError(f"backend cuda: numba.cuda cannot be imported ({err}); "
                           "install the extra: pip install -e \".[cuda]\"") from None
    return cuda


def simulated():
    """True when ``numba.cuda`` is numba's CUDA simulator."""
    return _cuda_module().jit.__module__.endswith("simulator.api")


def available():
    """Check that the ``cuda`` backend can run here: returns what it runs on (the device's name,
    or ``"numba CUDA simulator"``); raises :class:`BackendError` naming what is missing
    (numba-cuda, a GPU or its driver)."""
    cuda = _cuda_module()
    if simulated():
        return "numba CUDA simulator"
    if getattr(cuda, "implementation", "Built-in") != "NVIDIA":
        raise BackendError("backend cuda needs numba-cuda (found only numba's built-in, deprecated CUDA target); "
                           "install the extra: pip install -e \".[cuda]\"")
    if not cuda.is_available():
        raise BackendError("backend cuda: no usable NVIDIA GPU here (numba.cuda.is_available() is False: no device, "
                           "no driver, or no CUDA runtime; `python -c 'from numba import cuda; cuda.detect()'` "
                           "tells which); run with backend: cpu")
    dev = cuda.get_current_device()
    name = dev.name.decode() if isinstance(dev.name, bytes) else str(dev.name)
    return f"{name} (compute capability {dev.compute_capability[0]}.{dev.compute_capability[1]})"


def check_backend(backend):
    """Validate a backend name and, for ``cuda``, that it can run here (:func:`available`);
    returns the description of what it runs on (``"cpu"`` for the CPU)."""
    if backend not in BACKENDS:
        raise BackendError(f"backend = {backend!r} is outside the allowed set: {' | '.join(BACKENDS)}")
    return "cpu" if backend == "cpu" else available()


def make_fluid(backend, geometry, rates, body_force=(0.0, 0.0, 0.0), dtype=np.float64):
    """The fluid of ``backend`` on ``geometry``: ``solver.lbm.fluid.Fluid`` for ``cpu``,
    ``fluid.DeviceFluid`` for ``cuda`` (after :func:`check_backend`)."""
    check_backend(backend)
    if backend == "cpu":
        from ..lbm.fluid import Fluid
        return Fluid(geometry, rates, body_force, dtype)
    from .fluid import DeviceFluid
    return DeviceFluid(geometry, rates, body_force, dtype)


def make_ibm(backend, fluid, a_input, forcing=None, inner="lattice", measure_slip=False):
    """The immersed boundaries of ``backend`` on ``fluid`` (``make_fluid``): the host
    ``solver.ibm.ibm.IBM`` for ``cpu``, ``coupling.DeviceIBM`` (forcing, inner fractions and body
    solves on the device) for ``cuda``."""
    if backend == "cpu":
        from ..ibm.ibm import IBM
        return IBM(fluid, a_input, forcing, inner, measure_slip)
    check_backend(backend)
    from .coupling import DeviceIBM
    return DeviceIBM(fluid, a_input, forcing, inner, measure_slip)


def placement(backend, device):
    """What runs where with ``backend`` on ``device`` (``check_backend``'s description), for the
    output's attributes: a dict of the parts of a step and the processor each runs on."""
    host = "host CPU"
    on = host if backend == "cpu" else f"device: {device}"
    return {"ran_fluid": on, "ran_immersed_boundaries": on, "ran_body_solves": on,
            "ran_contacts_and_time_integration": host}
