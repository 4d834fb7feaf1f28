"""`capjax sweep --steady`: a TOML scene continued along one parameter, written to NetCDF.

`problem_from_scene` turns a `capjax.scene.Scene` into a fit problem and its parameters;
`steady_sweep(scene, vary, out)` continues it along the one varied parameter (`steady_branch`)
and writes the branch (`branch_dataset`). See docs/guide/continuation.md.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import capjax

from ..problems import AbstractFitProblem, ExtensionalFlowScene, FieldScene
from .branch import Branch
from .follow import steady_branch
from .methods import StepControl

_TABLE_OF = {"Ca_f": "flow", "Ca_e": "electric", "C": "membrane"}


def problem_from_scene(scene) -> tuple[AbstractFitProblem, tuple[float, float]]:
    """The fit problem of a `capjax.scene.Scene` (its built model, solver controls and rest shape)
    and its parameters: extensional flow (`ExtensionalFlowScene`, theta = (Ca_f, C)) or an
    electric field in a quiescent fluid (`FieldScene`, (Ca_e, C)). A ValueError names what
    cannot be continued (a law other than Skalak with E_s = 1, a field combined with a flow)."""
    scene.check_fixed_resolution("continuation")
    m = scene.membrane
    if m.law != "skalak" or m.shear_modulus is not None or m.young_modulus != 1.0:
        raise ValueError(
            "membrane: continuation needs the Skalak law with membrane.young_modulus = 1 (capillary numbers "
            f"in E_s) and no membrane.shear_modulus; got law = {m.law!r}, young_modulus = {m.young_modulus:g}, "
            f"shear_modulus = {m.shear_modulus}"
        )
    model = scene.build()
    controls = {"t1": float(scene.run.t_end), "options": scene.run.solve_options().resolve(model)[0]}
    rest = (jnp.asarray(model.rest.r), jnp.asarray(model.rest.y))
    if scene.electric is None:
        if scene.flow.kind != "extensional":
            raise ValueError(
                f"flow.kind: continuation needs 'extensional' flow or an [electric] field, got {scene.flow.kind!r}"
            )
        problem = ExtensionalFlowScene(rest_r=rest[0], rest_y=rest[1], base_model=model, **controls)
        return problem, (float(scene.flow.Ca_f), float(m.C))
    if scene.flow.kind != "quiescent":
        raise ValueError("flow.kind: continuation of an [electric] scene needs a quiescent fluid (no [flow] Ca_f)")
    if scene.charge_state:
        raise ValueError("electric.periodic: continuation needs periodic = true (no membrane charge state)")
    problem = FieldScene(rest_r=rest[0], rest_y=rest[1], base_model=model, **controls)
    return problem, (float(scene.electric.Ca_e), float(m.C))


def _varied(problem: AbstractFitProblem, vary: dict) -> tuple[str, np.ndarray]:
    if not isinstance(vary, dict) or len(vary) != 1:
        got = sorted(vary) if isinstance(vary, dict) else vary
        raise ValueError(f"--vary: --steady continues along exactly one parameter, got {got!r}")
    ((key, values),) = vary.items()
    name = key.split(".")[-1]
    if name not in problem.names or ("." in key and key.split(".")[0] != _TABLE_OF[name]):
        raise ValueError(
            f"--vary {key}: not a continuable parameter of this scene; continuable: "
            f"{', '.join(f'{_TABLE_OF[n]}.{n}' for n in problem.names)}"
        )
    v = np.asarray(values, dtype=float).ravel()
    if v.size < 2 or not np.all(np.isfinite(v)) or v[0] == v[-1]:
        raise ValueError(f"--vary {key}: at least two finite values with a range (start != stop), got {v.tolist()}")
    if np.any(v < 0):
        raise ValueError(f"--vary {key}: values must be >= 0, got {v.tolist()}")
    return name, v


def branch_dataset(branch: Branch, scene_json: str, wall_s: float):
    """The branch as an `xarray.Dataset` (dimension `point`, coordinate the parameter)."""
    import xarray as xr

    p = branch.name
    events = [
        {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(e).items() if k not in ("r", "y")}
        for e in branch.folds + branch.bifurcations
    ]
    ds = xr.Dataset(
        {
            "deformation": ("point", branch.deformation),
            "max_rate": ("point", branch.rate),
            "residual": ("point", branch.residual),
            "dp_ds": ("point", branch.dp_ds),
            "arclength": ("point", branch.arclength),
            "leading_symmetric": ("point", np.real(branch.symmetric)),
            "leading_symmetric_imag": ("point", np.imag(branch.symmetric)),
            "leading_antisymmetric": ("point", np.real(branch.antisymmetric)),
            "leading_antisymmetric_imag": ("point", np.imag(branch.antisymmetric)),
            "block_coupling": ("point", branch.coupling),
            "dimple": ("point", branch.dimple),
            "newton_iterations": ("point", branch.iterations),
            "r": (("point", "node"), branch.r),
            "y": (("point", "node"), branch.y),
        },
        coords={p: ("point", branch.parameter)},
        attrs={
            "scene": scene_json,
            "status": branch.status,
            "method": branch.method,
            "parameter": p,
            "events": json.dumps(events),
            "wall_time_s": wall_s,
            "capjax_version": getattr(capjax, "__version__", "unknown"),
        },
    )
    ds["leading_symmetric"].attrs["units"] = "1/t_H"
    ds["leading_antisymmetric"].attrs["units"] = "1/t_H"
    return ds


def steady_sweep(scene, vary: dict, out: Path, *, overwrite: bool = False, progress: bool = True) -> int:
    """`capjax sweep SCENE --steady --vary NAME=...`: the steady branch of `scene` continued along
    the one varied parameter from the first of `vary`'s values to the last (pseudo-arclength;
    parameter steps at most the values' spacing), written to `out/NAME_branch.nc` (dimension
    `point`, coordinate the parameter; see `branch_dataset`). Prints a line per point (the
    parameter, D to 6 digits, the stability by symmetry class) and the folds and bifurcations.

    **Returns:** 0 (the branch reached the last value), 3 (continuation failed: the partial
    branch is written), 2 (bad input: a message `capjax: error: ...` on stderr, nothing run)."""
    try:
        problem, theta = problem_from_scene(scene)
        name, values = _varied(problem, vary)
        out = Path(out)
        path = out / f"{scene.name}_branch.nc"
        if path.exists() and not overwrite:
            raise ValueError(f"{path} exists: remove it or pass --overwrite")
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out}: not a folder")
    except ValueError as e:
        print(f"capjax: error: {e}", file=sys.stderr)
        return 2
    start, stop = float(values[0]), float(values[-1])
    spacing = float(np.min(np.abs(np.diff(values))[np.abs(np.diff(values)) > 0])) / abs(stop - start)
    control = StepControl(ds=min(0.05, spacing), ds_min=min(1e-4, spacing), ds_max=max(min(0.25, spacing), 1e-4))
    t0 = time.perf_counter()
    echo = print if progress else (lambda line: None)
    try:
        branch = steady_branch(
            problem, name, start, stop, theta=theta, control=control, max_points=10_000, on_point=echo
        )
    except RuntimeError as e:
        print(f"capjax: error: continuation failed: {e}", file=sys.stderr)
        return 3
    wall = time.perf_counter() - t0
    if not progress:
        for k in range(len(branch)):
            print(branch.line(k))
    for e in branch.folds + branch.bifurcations:
        print(e.describe(name))
    if not branch.folds and not branch.bifurcations:
        print("no folds or bifurcations")
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{path.name}.tmp"
    branch_dataset(branch, scene.to_json(), wall).to_netcdf(tmp, engine="h5netcdf")
    tmp.replace(path)
    print(f"{len(branch)} points, {branch.status}, {wall:.1f} s: {path}")
    return 0 if branch.ok else 3


__all__ = ["branch_dataset", "problem_from_scene", "steady_sweep"]
