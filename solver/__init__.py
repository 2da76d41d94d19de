"""aggloforce: particle-resolved lattice-Boltzmann simulation of forces inside agglomerates."""
import functools
import os
import subprocess

__version__ = "0.1.0"


@functools.lru_cache(maxsize=1)
def code_commit():
    """The git commit of the checkout this package runs from (``git rev-parse HEAD``), with
    ``+dirty`` where tracked files of the checkout differ from it; ``unknown`` outside a git
    checkout (an installed wheel, a copy without ``.git``). Recorded in every netCDF file written
    (attribute ``code_commit``, ``solver/io/netcdf.py``): the provenance of a run."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0 or not head.stdout.strip():
            return "unknown"
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty else "")
