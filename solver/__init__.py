"""aggloforce: particle-resolved lattice-Boltzmann simulation of forces inside agglomerates."""
import functools
import os
import subprocess

__version__ = "0.1.0"


# tracked paths that no run reads: the generated reports and notes (docs/) and the Markdown
# pages; a change there (a report generated in the checkout that runs the study) leaves a run clean
NOT_READ_BY_RUNS = (":(top,exclude)docs", ":(top,exclude)*.md")  # without glob magic * crosses "/"


def checkout_commit(path):
    """The git commit of the checkout holding ``path`` (``git rev-parse HEAD``), with ``+dirty``
    where tracked files that a run can read differ from it (every tracked file but those of
    :data:`NOT_READ_BY_RUNS`); ``unknown`` outside a git checkout (an installed wheel, a copy
    without ``.git``)."""
    try:
        head = subprocess.run(["git", "-C", path, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0 or not head.stdout.strip():
            return "unknown"
        dirty = subprocess.run(["git", "-C", path, "status", "--porcelain", "--untracked-files=no", "--",
                                ":(top)", *NOT_READ_BY_RUNS],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty else "")


@functools.lru_cache(maxsize=1)
def code_commit():
    """The commit of the checkout this package runs from (:func:`checkout_commit`), recorded in
    every netCDF file written (attribute ``code_commit``, ``solver/io/netcdf.py``): the provenance
    of a run."""
    return checkout_commit(os.path.dirname(os.path.abspath(__file__)))
