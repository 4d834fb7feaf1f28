"""The persistent compilation cache (`capjax.cache`): where it lives, that capjax's run solve can
be stored in it (no host callback), and that a run loaded from it equals one compiled afresh, bit
for bit, also when its entries have been corrupted (they are then compiled again)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import numpy as np
import pytest
import xarray as xr

import capjax
from capjax import cache
from capjax.integrate import SolveOptions
from capjax.run import integrate_segment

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
    (tmp_path / "arg").mkdir()
    (tmp_path / "arg" / "entry-cache").write_bytes(b"x" * 10)
    assert cache.cache_size(tmp_path / "arg") == (1, 10)
    assert cache.clear_compilation_cache(tmp_path / "arg") == tmp_path / "arg"
    assert not (tmp_path / "arg").exists()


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
    warm, log = _run(tmp_path, "warm", folder)
    assert warm.attrs["compiles_from_cache"] >= 2, log  # the segment function and the snapshot
    for f in stored:  # a damaged cache: every entry unreadable
        f.write_bytes(b"not an executable")
    damaged, log = _run(tmp_path, "damaged", folder)
    assert damaged.attrs["compiles_from_cache"] == 0, log
    for ds in (warm, damaged):
        for name, var in fresh.data_vars.items():
            if name != "wall_time":
                np.testing.assert_array_equal(ds[name].values, var.values, err_msg=name)
        assert ds.attrs["num_steps"] == fresh.attrs["num_steps"]
