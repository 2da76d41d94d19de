"""Shared fixtures: the command line in a subprocess (``cli``), case files (``write_case``) and
the thread-count check (``same_at_1_and_2_threads``).

``tests`` is a package (``__init__.py`` in every folder): one test module imports the setup
helpers of another by its package path (``from tests.ibm.test_ibm import _scene_bodies``).
"""
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

TESTS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(TESTS)


def _cli_env():
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p)
    return env


@pytest.fixture(scope="session")
def cli():
    """``cli(*args, cwd=DIR)``: run ``python -m solver ARGS`` of this checkout in a subprocess and
    return the ``CompletedProcess`` (text stdout and stderr captured)."""
    env = _cli_env()

    def run(*args, cwd):
        return subprocess.run([sys.executable, "-m", "solver", *map(str, args)], cwd=cwd,
                              capture_output=True, text=True, env=env)
    return run


@pytest.fixture(scope="session")
def cli_popen():
    """``cli_popen(*args, cwd=DIR, capture=False)``: start ``python -m solver ARGS`` without waiting
    (a ``Popen``; output discarded, or with ``capture`` piped as text for ``communicate``)."""
    env = _cli_env()

    def start(*args, cwd, capture=False):
        pipe = subprocess.PIPE if capture else subprocess.DEVNULL
        return subprocess.Popen([sys.executable, "-m", "solver", *map(str, args)], cwd=cwd, env=env,
                                stdout=pipe, stderr=pipe, text=capture)
    return start


@pytest.fixture(scope="session")
def write_case():
    """``write_case(path, spec)``: write the case dict ``spec`` as YAML to ``path``; returns ``path``."""
    def write(path, spec):
        path.write_text(yaml.safe_dump(spec))
        return path
    return write


def _flatten(x, key="result"):
    """``(key, ndarray)`` pairs of a result made of arrays, numbers and (nested) tuples, lists, dicts."""
    if isinstance(x, dict):
        for k in sorted(x):
            yield from _flatten(x[k], f"{key}[{k!r}]")
    elif isinstance(x, (tuple, list)):
        for i, v in enumerate(x):
            yield from _flatten(v, f"{key}[{i}]")
    else:
        yield key, np.asarray(x)


def assert_bitwise_equal(a, b):
    """``a`` and ``b`` (arrays, numbers, nested containers of them) agree bit for bit: same
    structure, shapes, dtypes and bytes (so NaN = NaN and -0.0 != 0.0)."""
    fa, fb = list(_flatten(a)), list(_flatten(b))
    assert [k for k, _ in fa] == [k for k, _ in fb], "results differ in structure"
    for (k, x), (_, y) in zip(fa, fb):
        assert x.shape == y.shape and x.dtype == y.dtype, f"{k}: {x.shape} {x.dtype} vs {y.shape} {y.dtype}"
        if x.dtype == object:
            assert x.tolist() == y.tolist(), k
        else:
            n = int(np.count_nonzero(np.ascontiguousarray(x).view(np.uint8) != np.ascontiguousarray(y).view(np.uint8)))
            assert n == 0, f"{k}: differs at 1 and 2 threads ({n} bytes)"


@pytest.fixture
def same_at_1_and_2_threads():
    """``check(fn)``: call ``fn()`` with numba at 1 and at 2 threads, assert that both results are
    bitwise identical (``assert_bitwise_equal``) and return the result. ``fn`` must build its
    state afresh on each call. The thread count is restored afterwards; skipped where numba has
    fewer than 2 threads."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread only (NUMBA_NUM_THREADS)")
    old = numba.get_num_threads()

    def check(fn):
        out = []
        try:
            for n in (1, 2):
                numba.set_num_threads(n)
                out.append(fn())
                assert numba.get_num_threads() == n
        finally:
            numba.set_num_threads(old)
        assert_bitwise_equal(out[0], out[1])
        return out[0]
    return check


def pytest_collection_modifyitems(config, items):
    """The workflow tests (the longest files: Snakemake runs of the solver) and the install test (a
    cold compile in a fresh install) first: with the two
    xdist workers taking whole files in collection order (``--dist loadfile``), the short files
    then fill in at the end instead of one worker finishing a long file alone."""
    items.sort(key=lambda item: 0 if os.sep + "workflow" + os.sep in str(item.path) or item.path.name == "test_install.py" else 1)
