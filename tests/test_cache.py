"""The persistent compilation cache (`capjax.cache`): where it lives, that capjax's run solve can
be stored in it (no host callback), and that a run loaded from it equals one compiled afresh, bit
for bit, also when its entries have been corrupted (they are then compiled again). The stored
exports (`cache.StoredFunction`): a loaded export traces nothing and gives the traced program's
outputs bit for bit; a truncated or foreign file is ignored and rewritten; keys that would be
unstable across processes are refused; arguments under a transformation take the traced path.
The compile accounting (`run.CompileCounter`): nested spans counted once."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import capjax
from capjax import cache
from capjax.integrate import SolveOptions
from capjax.run import CompileCounter, _union, integrate_segment

SCENE = """[scene]
name = "drop"
[shape]
kind = "sphere"
n = 8
[membrane]
law = "drop"
tension = 1.0
[flow]
Ca_f = 0.05
[run]
t_end = 0.4
save_every = 0.2
"""


def test_the_folder_comes_from_the_argument_then_the_environment_then_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.ENV, raising=False)
    assert cache.cache_dir() == cache.default_cache_dir()
    assert cache.default_cache_dir().parts[-2:] == ("capjax", "jax")
    monkeypatch.setenv(cache.ENV, str(tmp_path / "env"))
    assert cache.cache_dir() == tmp_path / "env"
    assert cache.cache_dir(tmp_path / "arg") == tmp_path / "arg"
    for off in ("off", "OFF", "none", "0", ""):
        assert cache.cache_dir(off) is None
        monkeypatch.setenv(cache.ENV, off)
        assert cache.cache_dir() is None and cache.cache_size() == (0, 0)
    (tmp_path / "arg" / cache.EXPORTS).mkdir(parents=True)
    (tmp_path / "arg" / "entry-cache").write_bytes(b"x" * 10)
    (tmp_path / "arg" / cache.EXPORTS / "f-0.jaxexport").write_bytes(b"y" * 5)
    assert cache.cache_size(tmp_path / "arg") == (2, 15) and cache.export_count(tmp_path / "arg") == 1
    assert cache.clear_compilation_cache(tmp_path / "arg") == tmp_path / "arg"  # `capjax cache clear`
    assert not (tmp_path / "arg").exists() and cache.export_count(tmp_path / "arg") == 0


def test_an_unusable_folder_is_a_clear_error(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="compilation cache: cannot create the folder"):
        cache.enable_compilation_cache(tmp_path / "file" / "jax")


def test_the_run_solve_has_no_host_callback():
    # JAX does not store a program with a host callback; diffrax adds one (an equinox runtime
    # check) when the first step dt0 is traced, so capjax passes it through FirstStepPID
    r, y = capjax.sphere(8)
    model = capjax.CapsuleModel.create(r, y, capjax.ConstantTension(1.0), capjax.Extensional(0.05))
    t = np.asarray(0.0), np.asarray(1.0), np.asarray(1e-3)
    jaxpr = eqx.filter_make_jaxpr(integrate_segment)(model, model.initial_state(), *t, SolveOptions())[0]
    assert "callback" not in str(jaxpr)


def _run(tmp_path: Path, out: str, cache_dir: Path | str) -> tuple[xr.Dataset, str]:
    env = dict(os.environ, CAPJAX_CACHE_DIR=str(cache_dir))
    p = subprocess.run(
        [sys.executable, "-m", "capjax.cli", "run", str(tmp_path / "drop.toml"), "--out", str(tmp_path / out)]
        + ["--no-figure", "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    with xr.open_dataset(tmp_path / out / "drop.nc") as ds:
        return ds.load(), p.stdout + p.stderr


def test_cached_runs_equal_a_fresh_compile_and_a_corrupt_cache_is_ignored(tmp_path):
    (tmp_path / "drop.toml").write_text(SCENE)
    folder = tmp_path / "cache"
    fresh, _ = _run(tmp_path, "fresh", folder)  # compiles and stores
    stored = sorted(f for f in folder.rglob("*") if f.is_file())
    assert stored, "nothing was stored"
    assert len(list((folder / cache.EXPORTS).glob("*.jaxexport"))) == 2  # the segment function and the snapshot
    assert fresh.attrs["exports_loaded"] == 0
    warm, log = _run(tmp_path, "warm", folder)
    assert warm.attrs["compiles_from_cache"] >= 2, log  # the segment function and the snapshot
    assert warm.attrs["exports_loaded"] == 2, log  # neither traced
    assert "2 stored exports loaded" in log and "from the cache" in log
    for a in (fresh.attrs, warm.attrs):  # the parts of the compile time and the run time add up to the wall
        parts = a["compile_trace_s"] + a["compile_lower_s"] + a["compile_xla_s"]
        assert 0 < a["compile_time_s"] <= parts + 1e-9 and a["run_time_s"] > 0
    for f in stored:  # a damaged cache: every entry unreadable, every stored export cut short
        f.write_bytes(f.read_bytes()[:100] if f.suffix == ".jaxexport" else b"not an executable")
    damaged, log = _run(tmp_path, "damaged", folder)
    assert damaged.attrs["compiles_from_cache"] == 0 and damaged.attrs["exports_loaded"] == 0, log
    for ds in (warm, damaged):
        for name, var in fresh.data_vars.items():
            if name != "wall_time":
                np.testing.assert_array_equal(ds[name].values, var.values, err_msg=name)
        assert ds.attrs["num_steps"] == fresh.attrs["num_steps"]


@pytest.fixture(scope="module")
def segment_args():
    """One small run segment (drop, N = 8) and its traced program's outputs (`eqx.filter_jit`)."""
    r, y = capjax.sphere(8)
    model = capjax.CapsuleModel.create(r, y, capjax.ConstantTension(1.0), capjax.Extensional(0.05))
    args = (model, model.initial_state(), np.asarray(0.0), np.asarray(0.2), np.asarray(2e-4), SolveOptions())
    return args, jax.block_until_ready(eqx.filter_jit(integrate_segment)(*args))


def _equal(a, b):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _refuse(*args):
    raise AssertionError("traced, though the export was stored")


def test_a_stored_export_is_loaded_without_tracing_and_equals_the_traced_program(segment_args, tmp_path):
    args, traced = segment_args
    first = cache.StoredFunction(integrate_segment, "test.segment", folder=tmp_path)
    with CompileCounter() as cc:
        out = first(*args)
    assert cc.exports_stored == 1 and cc.exports_loaded == 0
    _equal(out, traced)  # bit for bit: the exported program is the traced one
    (path,) = tmp_path.glob("segment-*.jaxexport")
    # a new process's StoredFunction (no memory of the first): loads, never calls the function
    with CompileCounter() as cc:
        loaded = cache.StoredFunction(_refuse, "test.segment", folder=tmp_path)(*args)
    assert cc.exports_loaded == 1 and cc.exports_stored == 0
    _equal(loaded, traced)


class _Scaled(eqx.Module):
    a: jax.Array
    k: float
    how: object = eqx.field(static=True, default="plain")


def _scale(m: _Scaled, x):
    return {"y": m.a * x * m.k, "n": jnp.sum(x)}


TRUSTED = (*cache.TRUSTED, __name__.split(".")[0])  # this file's classes, for these tests only


def test_keys_name_shapes_and_static_values_and_refuse_unstable_ones(tmp_path):
    fn = cache.StoredFunction(_scale, "test.scale", folder=tmp_path, trusted=TRUSTED)

    def key(*args, trusted=TRUSTED):
        leaves, treedef = jax.tree.flatten(args)
        return cache.export_key(fn.name, treedef, leaves, [eqx.is_array(v) for v in leaves], trusted)

    m, x = _Scaled(jnp.ones(3), 2.0), np.arange(3.0)
    base = key(m, x)
    assert base is not None and base == key(_Scaled(jnp.zeros(3), 2.0), x + 1)  # values of arrays: not in the key
    others = [key(_Scaled(jnp.ones(4), 2.0), np.arange(4.0)), key(_Scaled(jnp.ones(3), 3.0), x)]
    others += [key(m, x.astype(np.float32)), key(_Scaled(jnp.ones(3), 2.0, "other"), x)]
    assert len({base, *others}) == 5
    assert key(_Scaled(jnp.ones(3), 2.0, lambda v: v), x) is None  # a function: no stable key
    with pytest.warns(UserWarning, match="static"):  # equinox's warning: a static array is unusual
        elided = _Scaled(jnp.ones(3), 2.0, np.zeros(2000))
    assert key(elided, x) is None  # an elided array repr
    assert key(m, x, trusted=cache.TRUSTED) is None  # a class from outside capjax and its libraries
    # called: the stored program, the traced one for an unstable key and under vmap
    np.testing.assert_array_equal(fn(m, x)["y"], 2.0 * x)
    np.testing.assert_array_equal(fn(_Scaled(jnp.ones(3), 2.0, lambda v: v), x)["y"], 2.0 * x)
    batched = jax.vmap(lambda k: fn(_Scaled(jnp.ones(3), k), x)["n"])(jnp.arange(2.0))
    np.testing.assert_array_equal(batched, [3.0, 3.0])
    (path,) = tmp_path.glob("scale-*.jaxexport")
    # a truncated, emptied or foreign file is ignored (traced again) and rewritten, never fatal
    whole = path.read_bytes()
    for damage in (whole[: len(whole) // 2], b"", b"CAPJAXEX1\n" + bytes(64), whole[:-1] + b"x"):
        path.write_bytes(damage)
        with CompileCounter() as cc:
            again = cache.StoredFunction(_scale, "test.scale", folder=tmp_path, trusted=TRUSTED)(m, x)
        assert cc.exports_loaded == 0 and cc.exports_stored == 1
        np.testing.assert_array_equal(again["y"], 2.0 * x)
    with CompileCounter() as cc:  # rewritten whole: loaded by the next one
        loaded = cache.StoredFunction(_refuse, "test.scale", folder=tmp_path, trusted=TRUSTED)(m, x)
    np.testing.assert_array_equal(loaded["y"], 2.0 * x)
    assert cc.exports_loaded == 1


def test_compile_time_counts_nested_spans_once():
    assert _union([(0.0, 1.0), (0.5, 2.0), (3.0, 4.0), (3.2, 3.5)]) == pytest.approx(3.0)
    assert _union([]) == 0.0
    v = np.arange(7.0)
    with CompileCounter() as cc:
        jax.block_until_ready(jax.jit(lambda v: jnp.sin(v) * 3.0 + 1.25)(v))
    assert cc.count == 1 and cc.seconds > 0
    assert max(cc.trace_s, cc.lower_s, cc.xla_s) <= cc.seconds <= cc.trace_s + cc.lower_s + cc.xla_s + 1e-9
    assert "from the cache" in cc.summary()


def test_a_program_with_lapack_least_squares_is_stored_and_loaded(tmp_path):
    # Levenberg-Marquardt's linear solves call LAPACK routines whose custom calls jax.export does not
    # guarantee across jaxlib versions; a stored export is keyed by the jaxlib version, so they are
    # allowed (`cache._export`), and the loaded program equals the traced one bit for bit
    def solve(a, b):
        return jnp.linalg.lstsq(a, b)[0], jnp.linalg.svd(a)[1]

    a = jnp.asarray(np.random.default_rng(0).normal(size=(6, 3)))
    b = jnp.arange(6.0)
    with CompileCounter() as cc:
        first = cache.StoredFunction(solve, "test.lstsq", folder=tmp_path)(a, b)
    assert cc.exports_stored == 1
    with CompileCounter() as cc:
        loaded = cache.StoredFunction(_refuse, "test.lstsq", folder=tmp_path)(a, b)
    assert cc.exports_loaded == 1
    _equal(loaded, first)
    _equal(first, eqx.filter_jit(solve)(a, b))


def test_a_package_storing_its_programs_puts_its_source_in_the_key():
    # inverse's programs (`inverse.derivative.STORED_SOURCES`) are keyed by inverse's source as well:
    # an edited inverse never loads a program traced from its older code
    from inverse.derivative import STORED_SOURCES
    from inverse.steady import WarmStart

    warm = WarmStart(state=capjax.State(*capjax.sphere(8)), valid=jnp.asarray(True))
    leaves, treedef = jax.tree.flatten((warm,))
    dynamic = [eqx.is_array(leaf) for leaf in leaves]
    assert cache.export_key("f", treedef, leaves, dynamic) is None  # an inverse class, inverse's source not in the key
    key = cache.export_key("f", treedef, leaves, dynamic, sources=STORED_SOURCES)
    assert key is not None and f"inverse {cache._source_digest('inverse')}" in key
