import os
from pathlib import Path

# One persistent compilation cache for the test session and every process it starts (CLI runs,
# notebooks): a program that several tests build alike is compiled once. Cached and uncached
# programs give bitwise-equal results (tests/test_cache.py). `CAPJAX_CACHE_DIR` moves or
# (`off`) disables it; JAX itself reads `JAX_COMPILATION_CACHE_DIR` in the notebooks' processes.
_CACHE = os.environ.setdefault("CAPJAX_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "jax"))

import jax  # noqa: E402
import pytest  # noqa: E402

from capjax.cache import enable_compilation_cache  # noqa: E402

jax.config.update("jax_enable_x64", True)
_folder = enable_compilation_cache(_CACHE)
if _folder is not None:
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_folder))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")


def central_gradient(f, p, *args, h: float = 1e-4):
    """Central differences of the scalar `f(p, *args)` in each component of the 1-D `p`
    (truncation O(h^2)); the reference the tests hold exact gradients to."""
    import jax.numpy as jnp
    import numpy as np

    out = []
    for k in range(p.size):
        e = jnp.zeros(p.size).at[k].set(h)
        out.append((float(f(p + e, *args)) - float(f(p - e, *args))) / (2 * h))
    return np.asarray(out)


def pytest_collection_modifyitems(config, items):
    """The longest files first (the notebooks run in subprocesses for minutes), so that with
    `-n 2 --dist loadscope` no worker is left with one of them at the end. loadscope keeps a file's
    tests on one worker (its module fixtures and compiled functions are shared), except that each
    test class is a scope of its own: the notebooks are one class each (tests/test_notebooks.py).
    `--no-loadscope-reorder` (pyproject's addopts) keeps this order: by default xdist sorts the scopes
    by their number of tests, which put the one-test notebook classes last, one after another."""
    first = ("test_notebooks.py", "test_small_deformation.py")
    items.sort(key=lambda item: next((i for i, f in enumerate(first) if item.path.name == f), len(first)))


@pytest.fixture
def no_fit_compile(monkeypatch):
    """Fail if `capjax fit` gets as far as building its model or compiling a solve: for the tests
    that bad input is refused before any compile."""
    from inverse import fit, scenes, series

    def refuse(*a, **k):
        raise AssertionError("compiled before the input was validated")

    monkeypatch.setattr(fit, "_lm_runner", refuse)
    monkeypatch.setattr(series, "fit_series", refuse)
    monkeypatch.setattr(scenes, "scene_fit", refuse)
