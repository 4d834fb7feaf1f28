r"""The batch: one model pytree with stacked leaves where the cases differ, and the vmapped
programs that integrate and observe it.

Every case's model is `scene.replace(...).build()`; all of them must have the same pytree
structure and array shapes (one compiled program serves the batch), else a `ValueError` names
the parameter that changes the compiled structure (e.g. `flow.viscosity_ratio` 1 against not 1:
$\lambda=1$ compiles no double layer; `membrane.kappa_b` 0 against not 0; `shape.n`; a `kind`;
`check_cases`). The leaves that differ between the cases are stacked along a leading `case`
axis (Python numbers become float64 arrays); the leaves all cases share stay as they are,
unbatched, as `capjax run` compiles them (`Batch`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..cache import StoredFunction
from ..capsule import CapsuleModel
from ..diagnostics import snapshot
from ..integrate.options import SolveOptions
from ..run import integrate_segment
from ..scene import Scene
from .vary import Case


def _same(a, b) -> bool:
    if isinstance(a, (jax.Array, np.ndarray)) or isinstance(b, (jax.Array, np.ndarray)):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b))
    return type(a) is type(b) and a == b


def _shape_of(x):
    return (np.shape(x), np.asarray(x).dtype) if isinstance(x, (jax.Array, np.ndarray)) else type(x)


def structure_difference(a: CapsuleModel, b: CapsuleModel) -> str | None:
    """Where two models differ in what the compiled program depends on (pytree structure, static
    fields, array shapes and dtypes), as the model's field name; None if they compile alike."""
    for f in dataclasses.fields(a):
        fa, fb = getattr(a, f.name), getattr(b, f.name)
        la, ta = jax.tree.flatten(fa)
        lb, tb = jax.tree.flatten(fb)
        if ta != tb or [_shape_of(x) for x in la] != [_shape_of(x) for x in lb]:
            return f"model.{f.name}"
    return None


def varying_leaves(models: Sequence[CapsuleModel]) -> tuple[int, ...]:
    """The indices (in `jax.tree.leaves` order) of the model leaves that differ between `models`."""
    cols = [jax.tree.leaves(m) for m in models]
    return tuple(j for j, leaf in enumerate(cols[0]) if not all(_same(leaf, c[j]) for c in cols[1:]))


class Batch(eqx.Module):
    """The models of a batch as two pytrees: `varied` (the leaves a sweep varies, stacked along the
    case axis; None elsewhere) and `shared` (the others, which every case has alike; None where
    varied); `eqx.combine(varied_i, shared)` is case i's model. Which leaves vary is the sweep's
    (`varying_leaves` of all its cases), not a chunk's, so that every chunk runs one program."""

    varied: CapsuleModel
    shared: CapsuleModel

    @classmethod
    def stack(cls, models: Sequence[CapsuleModel], varying: Sequence[int]) -> Batch:
        leaves0, treedef = jax.tree.flatten(models[0])
        cols = [jax.tree.leaves(m) for m in models]
        varied, shared = [], []
        for j, leaf in enumerate(leaves0):
            column = [c[j] for c in cols]
            if j in varying:
                varied.append(
                    jnp.asarray(np.stack([np.asarray(x, dtype=np.result_type(x, np.float64)) for x in column]))
                )
                shared.append(None)
            elif all(_same(leaf, x) for x in column[1:]):
                varied.append(None)
                shared.append(leaf)
            else:
                raise ValueError(
                    f"--vary: the cases differ in a model leaf ({jax.tree_util.keystr(_leaf_path(models[0], j))}) "
                    "that no single varied parameter changes: sweep the parameters one at a time"
                )
        return cls(jax.tree.unflatten(treedef, varied), jax.tree.unflatten(treedef, shared))


def _leaf_path(model: CapsuleModel, j: int):
    return jax.tree_util.tree_flatten_with_path(model)[0][j][0]


def _batch_segment(varied, shared, states, t0, t1, dt0, options: SolveOptions):
    one = lambda v, s, a, b, d: integrate_segment(eqx.combine(v, shared), s, a, b, d, options)
    return jax.vmap(one)(varied, states, t0, t1, dt0)


def _batch_snapshot(varied, shared, states, t):
    return jax.vmap(lambda v, s, ti: snapshot(eqx.combine(v, shared), s, ti))(varied, states, t)


# compiled once per batch shape, and exported beside the compilation cache (`capjax.cache.StoredFunction`):
# a later process, a Dask worker among them, loads the traced program instead of tracing diffrax's solve again
batch_segment = StoredFunction(_batch_segment, "capjax.sweep.batch_segment")
batch_snapshot = StoredFunction(_batch_snapshot, "capjax.sweep.batch_snapshot")


def check_cases(scene: Scene, todo: Sequence[Case]) -> tuple[dict[Case, CapsuleModel], tuple[int, ...]]:
    """Build the models that tell whether one program serves every case: the first case's, and the
    first case with each varied parameter changed alone to each of its values. A `ValueError` names a
    value the scene refuses, or the parameter that changes the compiled structure. Returns the
    models built, by case (the chunks reuse them), and the model leaves that vary (`varying_leaves`)."""
    ref = todo[0]
    built: dict[Case, CapsuleModel] = {}

    def build(case: Case) -> CapsuleModel:
        if case not in built:
            try:
                built[case] = case.scene(scene).build()
            except ValueError as e:
                what = ", ".join(f"{k} = {v!r}" for k, v in case.values)
                raise ValueError(f"--vary: the case {what}: {e}") from None
        return built[case]

    m0 = build(ref)
    for p, (full, v0) in enumerate(ref.values):
        for v in dict.fromkeys(c.values[p][1] for c in todo):
            case = Case(ref.values[:p] + ((full, v),) + ref.values[p + 1 :])
            where = structure_difference(m0, build(case))
            if where is not None:
                raise ValueError(
                    f"--vary {full}: the values {v0!r} and {v!r} give models that differ in {where} (a structural "
                    "choice, e.g. viscosity_ratio 1 compiles no double layer, kappa_b 0 no bending; or a different "
                    "N or kind); one compiled program serves a sweep: split it where the structure changes"
                )
    return built, varying_leaves(list(built.values()))


__all__ = ["Batch", "batch_segment", "batch_snapshot", "check_cases", "structure_difference", "varying_leaves"]
