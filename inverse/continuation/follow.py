r"""Following a branch: `continue_branch` (the roots of a family from a point, by a continuation
method, with the folds and bifurcations located) and `steady_branch` (a problem's steady branch
in one of its parameters).

**Events.** A fold: the parameter's arclength derivative $dp/ds$ (the tangent's parameter
component) changes sign. A bifurcation: the leading real eigenvalue of one class changes sign
(in the symmetric class away from a fold; an antisymmetric one is a symmetry-breaking
pitchfork). Each is located by the Illinois variant of regula falsi on the arclength step from
the point before it, until the parameter is known to `locate_rtol` (relative).

Reference: Yu. A. Kuznetsov, Elements of Applied Bifurcation Theory (Springer, 3rd ed. 2004), ch. 10.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ..problems import AbstractFitProblem
from ..steady import implicit_steady
from .branch import Branch, Event, point_line
from .corrector import Linearization, correct, linearize
from .family import AbstractFamily, SteadyFamily, as_state, parameter_index
from .methods import AbstractContinuation, NaturalParameter, PseudoArclength, StepControl
from .newton import NewtonOptions
from .symmetry import reflection, stability, symmetry_bases


class _Point:
    """A branch point on the host: its linearization and what is recorded of it."""

    def __init__(self, family: AbstractFamily, lin: Linearization, bases, s: float):
        self.lin = lin
        self.u = lin.u
        self.s = s
        ob = lin.observed
        self.r, self.y = np.asarray(ob.r), np.asarray(ob.y)
        self.p = float(family.scale * lin.u[-1])
        self.dp_ds = float(family.scale * lin.tangent[-1])
        jc = np.asarray(lin.jf[:, :-1])
        self.stab = stability(jc, bases[0], bases[1], np.asarray(ob.grad_volume))
        self.d = float(ob.deformation)
        self.rate = float(ob.rate)
        self.dimple = float(ob.dimple)
        self.residual = float(lin.newton.residual)
        self.iterations = int(lin.newton.iterations)


def _accept(lin: Linearization, tangent_prev, control: StepControl) -> bool:
    turn = float(jnp.arccos(jnp.clip(jnp.dot(lin.tangent, tangent_prev), -1.0, 1.0)))
    return bool(lin.newton.converged) and int(lin.newton.iterations) <= control.slow and turn <= control.max_turn


def _easy(lin: Linearization, control: StepControl) -> bool:
    """A step that needed no Jacobian besides the last point's and at most `easy` chord iterations."""
    return int(lin.newton.jacobians) == 0 and int(lin.newton.iterations) <= control.easy


def _tests(pt: _Point) -> dict[str, float]:
    return {"fold": pt.dp_ds, "symmetric": pt.stab.symmetric.real, "antisymmetric": pt.stab.antisymmetric.real}


def _locate(family, method, options, bases, a: _Point, b: _Point, ds: float, key: str, rtol: float, max_iter=30):
    """Illinois regula falsi on the step length from `a` for a zero of the test `key` (`_tests`)."""
    ga, gb = _tests(a)[key], _tests(b)[key]
    lo, hi, glo, ghi = 0.0, ds, ga, gb
    best, side = b, 0
    for _ in range(max_iter):
        # the parameter moves at most by the bracket's width times the largest |dp/ds| seen
        slope = max(abs(a.dp_ds), abs(b.dp_ds), abs(best.dp_ds))
        if (hi - lo) * slope <= rtol * max(abs(best.p), 1e-12):
            return best, True
        sig = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        sig = min(max(sig, lo + 0.01 * (hi - lo)), hi - 0.01 * (hi - lo))
        t = a.lin.tangent
        lin = correct(family, a.u, method.direction(t), method.constraint(t), jnp.asarray(sig), a.lin.jf, t, options)
        if not bool(lin.newton.converged):
            return best, False
        pt = _Point(family, lin, bases, a.s + sig)
        g = _tests(pt)[key]
        best = pt
        if np.sign(g) == np.sign(glo):
            lo, glo = sig, g
            ghi = ghi / 2 if side == -1 else ghi
            side = -1
        else:
            hi, ghi = sig, g
            glo = glo / 2 if side == 1 else glo
            side = 1
        if g == 0:
            return best, True
    return best, False


def steady_branch(
    problem: AbstractFitProblem,
    name: str,
    start: float,
    stop: float,
    *,
    theta,
    method: AbstractContinuation = PseudoArclength(),
    control: StepControl = StepControl(),
    newton: NewtonOptions = NewtonOptions(),
    max_points: int = 200,
    warm=None,
    locate_rtol: float = 1e-4,
    on_point=None,
    end_at_fold: bool = False,
) -> Branch:
    r"""The steady branch of `problem` in its parameter `name` from `start` toward `stop`.

    The first point is a damped Newton solve at `start` from `warm` (a `State`, `Steady` or
    `WarmStart`; None: the rest shape), retried from the trajectory's steady state
    (`inverse.steady.implicit_steady`, compiled only then) if it fails. The branch is then
    followed by `continue_branch` (`end_at_fold`: end past the first fold). `theta`: all the
    problem's parameters in the order of `problem.names` (e.g. (Ca_f, C); the continued one is replaced by `start`).

    **Returns:** a `Branch` (its `r`, `y` the meridians; stability by the reflection classes)."""
    index = parameter_index(problem, name)
    if not (math.isfinite(start) and math.isfinite(stop) and start != stop):
        raise ValueError(f"start, stop: two different finite values of {name}, got {start!r}, {stop!r}")
    theta = jnp.asarray(theta, jnp.float64).at[index].set(start)
    x0 = as_state(problem, warm)

    def run(family, u0):
        return continue_branch(
            family,
            u0,
            stop,
            bases=bases,
            method=method,
            control=control,
            newton=newton,
            max_points=max_points,
            locate_rtol=locate_rtol,
            on_point=on_point,
            name=name,
            end_at_fold=end_at_fold,
        )

    family = SteadyFamily.create(problem, name, theta, x0, abs(stop - start))
    bases = symmetry_bases(reflection(family))
    try:
        return run(family, family.point(x0, start))
    except _StartFailed:
        st = implicit_steady(problem, theta)
        if not bool(st.ok):
            raise RuntimeError(
                f"no steady state at {name} = {start:g}: neither Newton from the warm state nor the trajectory"
            ) from None
        family = SteadyFamily.create(problem, name, theta, st.state, abs(stop - start))
        try:
            return run(family, family.point(st.state, start))
        except _StartFailed:
            raise RuntimeError(
                f"Newton does not converge from the trajectory's steady state at {name} = {start:g}"
            ) from None


class _StartFailed(Exception):
    pass


def continue_branch(
    family: AbstractFamily,
    u0,
    stop: float,
    *,
    bases: tuple[np.ndarray, np.ndarray],
    method: AbstractContinuation = PseudoArclength(),
    control: StepControl = StepControl(),
    newton: NewtonOptions = NewtonOptions(),
    max_points: int = 200,
    locate_rtol: float = 1e-4,
    on_point=None,
    name: str = "p",
    end_at_fold: bool = False,
) -> Branch:
    r"""Continue the roots of `family` from near `u0` (corrected at its parameter first) until the
    parameter passes `stop`, `max_points` points are made, or a step fails at `control.ds_min`
    (then `status` says why), or, with `end_at_fold`, at the first point past a fold (`status`
    "fold"), by `method` with the step control `control` (`inverse.continuation.methods`);
    then locate the folds and bifurcations between the points to `locate_rtol` (relative, in
    the parameter). `bases`: the symmetric and antisymmetric bases of the unknowns c
    (`symmetry_bases`); `on_point(line)` is called with a line on each new point.

    **Returns:** a `Branch`."""
    if not 2 <= max_points <= 100_000:
        raise ValueError(f"max_points: an integer in [2, 100000], got {max_points!r}")
    u0 = jnp.asarray(u0, jnp.float64)
    start = float(family.scale * u0[-1])
    direction = 1.0 if stop > start else -1.0
    e_p = jnp.zeros(u0.size).at[-1].set(1.0)

    # the first point: the parameter fixed (the natural constraint with ds = 0)
    jf0, _ = linearize(family, u0)
    lin = correct(family, u0, e_p, e_p, jnp.asarray(0.0), jf0, direction * e_p, newton)
    if not bool(lin.newton.converged):
        raise _StartFailed()
    points = [_Point(family, lin, bases, 0.0)]
    say = on_point or (lambda line: None)
    say(point_line(name, points[0].p, points[0].d, points[0].stab.symmetric, points[0].stab.antisymmetric))
    branch_status = "ok"
    ds = control.ds
    while True:
        a = points[-1]
        if (a.p - stop) * direction >= 0:
            break
        if len(points) >= max_points:
            branch_status = f"max_points ({max_points}) reached at {name} = {a.p:.6g}"
            break
        t = a.lin.tangent
        step = ds
        if isinstance(method, NaturalParameter):  # land on stop exactly
            step = direction * min(step, (stop - a.p) * direction / float(family.scale))
        lin = correct(family, a.u, method.direction(t), method.constraint(t), jnp.asarray(step), a.lin.jf, t, newton)
        if not _accept(lin, t, control):
            ds *= 0.5
            if ds < control.ds_min:
                branch_status = f"step below ds_min = {control.ds_min:g} at {name} = {a.p:.6g} (a fold or a turn)"
                break
            continue
        pt = _Point(family, lin, bases, a.s + abs(step))
        points.append(pt)
        say(point_line(name, pt.p, pt.d, pt.stab.symmetric, pt.stab.antisymmetric))
        if _easy(lin, control):
            ds = min(ds * control.grow, control.ds_max)
        if end_at_fold and np.sign(pt.dp_ds) != np.sign(a.dp_ds):
            branch_status = "fold"
            break

    folds, bifurcations = [], []
    for k in range(len(points) - 1):
        a, b = points[k], points[k + 1]
        ta, tb = _tests(a), _tests(b)
        fold = np.sign(ta["fold"]) != np.sign(tb["fold"])
        for key in ("fold", "symmetric", "antisymmetric"):
            if np.sign(ta[key]) == np.sign(tb[key]) or (key == "symmetric" and fold):
                continue
            pt, located = _locate(family, method, newton, bases, a, b, b.s - a.s, key, locate_rtol)
            ev = Event(
                kind="fold" if key == "fold" else "bifurcation",
                parameter=pt.p,
                deformation=pt.d,
                between=(k, k + 1),
                symmetry=None if key == "fold" else key,
                r=pt.r,
                y=pt.y,
                located=located,
            )
            (folds if key == "fold" else bifurcations).append(ev)
    return Branch(
        name=name,
        parameter=np.array([p.p for p in points]),
        deformation=np.array([p.d for p in points]),
        rate=np.array([p.rate for p in points]),
        residual=np.array([p.residual for p in points]),
        dp_ds=np.array([p.dp_ds for p in points]),
        arclength=np.array([p.s for p in points]),
        symmetric=np.array([p.stab.symmetric for p in points]),
        antisymmetric=np.array([p.stab.antisymmetric for p in points]),
        coupling=np.array([p.stab.coupling for p in points]),
        dimple=np.array([p.dimple for p in points]),
        iterations=np.array([p.iterations for p in points]),
        r=np.stack([p.r for p in points]),
        y=np.stack([p.y for p in points]),
        folds=folds,
        bifurcations=bifurcations,
        status=branch_status,
        method=method.name,
    )


__all__ = ["continue_branch", "steady_branch"]
