"""The CUDA tests run the device kernels on numba's CUDA simulator: ``NUMBA_ENABLE_CUDASIM=1`` is
set here, before the test modules of this folder import ``numba.cuda`` (``solver.cuda`` re-reads
numba's configuration when numba was imported earlier in the session). A module whose
``numba.cuda`` is not the simulator skips itself with the reason (``cudasim.simulator_or_skip``)."""
import os

os.environ["NUMBA_ENABLE_CUDASIM"] = "1"
