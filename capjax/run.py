"""Run a scene end to end: build, integrate, diagnose, write."""

from __future__ import annotations

import time
import equinox as eqx
import jax
import numpy as np

from . import __version__
from .diagnostics import snapshots
from .integrate.solve import simulate
from .scene import Scene


def run_scene(scene: Scene, progress: bool = False):
    """Integrate `scene`; returns `(trajectory, dataset)`. The dataset holds every
    saved snapshot up to the stopping time plus the final state, and the run's
    status, diagnosis, solver statistics, wall time and error estimate."""
    import jax.numpy as jnp

    model = scene.build()
    ts = scene.save_times()
    t0 = time.perf_counter()
    traj = eqx.filter_jit(simulate)(
        model, scene.t_end, jnp.asarray(ts), solver=scene.solver, rtol=scene.rtol, atol=scene.atol,
        dt0=scene.dt, max_steps=scene.max_steps, steady_tol=scene.steady_tol, progress=progress,
    )
    traj = jax.block_until_ready(traj)
    wall = time.perf_counter() - t0
    valid = np.isfinite(np.asarray(traj.ts))
    states = jax.tree.map(lambda a: jnp.asarray(a)[valid], traj.states)
    times = np.asarray(traj.ts)[valid]
    snaps = eqx.filter_jit(snapshots)(model, states)
    from .io.netcdf import to_dataset

    attrs = {
        "capjax_version": __version__,
        "scene": scene.as_dict(),
        "status": traj.status(),
        "diagnosis": traj.diagnosis(),
        "num_steps": int(traj.num_steps),
        "num_vector_field_evaluations": int(traj.num_evaluations),
        "wall_time_s": wall,
        "error_estimate_spectral_tail": float(np.asarray(snaps.spectral_tail)[-1]),
        "t_final": float(traj.t_final),
    }
    return traj, to_dataset(times, snaps, attrs)
