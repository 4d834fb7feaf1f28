r"""The one Levenberg–Marquardt driver of `inverse`: the compiled solve (`lm_runner`, used by the
steady fit, the time-series fit and the designs) and the multi-start / restart / keep-best loop
around it (`multistart`, used by `fit` and `fit_series`).

Parameters are fitted in logarithms, $p=\log\theta_{free}$; the others stay at their start
values. From each start LM is restarted from where it stopped (a fresh trust region) while the
Gauss–Newton step there exceeds `GN_STEP_LIMIT` standard errors: a trust region shrunk by
rejected trial steps (failed solves, a curved valley) can make LM stop on a small step short
of the minimum. The start with the smallest $\chi^2$ is kept.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .noise import GN_STEP_LIMIT, gauss_newton_step_in_se
from .result import result_message


def lm_runner(fn, rtol: float, atol: float, max_steps: int, jac: str = "fwd", follow=None):
    """A jitted `optimistix.LevenbergMarquardt` solve of `fn(p, args) -> (residuals, aux)`; `run(p0,
    args)` returns the estimate, the result code, the steps, and the residuals, aux and Jacobian at
    the accepted iterate (as the solver holds them). Shared by the steady, time-series and design fits.

    `follow(args, aux) -> args`: after every LM step the arguments are updated from the aux at the
    accepted iterate (continuation: the warm steady state follows the iterate), in the same
    compiled loop (the solver's own `init`/`step`, as `optimistix.least_squares` runs them)."""
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    options = {"jac": jac}

    if follow is None:

        @eqx.filter_jit
        def run(p0, args):
            sol = optx.least_squares(
                fn, solver, p0, args, has_aux=True, max_steps=max_steps, throw=False, options=options
            )
            info = sol.state.f_info
            return sol.value, sol.result, sol.stats["num_steps"], info.residual, sol.state.aux, info.jac.as_matrix()

        return run

    @eqx.filter_jit
    def run_following(p0, args):
        tags = frozenset()
        # as `optimistix.least_squares` prepares its function (the Jacobian's jaxpr must be stable)
        f = eqx.filter_closure_convert(fn, p0, args)
        f_struct, aux_struct = f.out_struct
        state0 = solver.init(f, p0, args, options, f_struct, aux_struct, tags)
        dyn0, static = eqx.partition(state0, eqx.is_array)

        def cond(carry):
            _, dyn, _ = carry
            return ~dyn.terminate & (dyn.num_steps < max_steps)

        args_dyn, args_static = eqx.partition(args, eqx.is_array)  # the scene's Python floats stay static

        def body(carry):
            y, dyn, a_dyn = carry
            a = eqx.combine(a_dyn, args_static)
            y, state, _ = solver.step(f, y, a, options, eqx.combine(dyn, static), tags)
            return y, eqx.filter(state, eqx.is_array), eqx.filter(follow(a, state.aux), eqx.is_array)

        y, dyn, _ = jax.lax.while_loop(cond, body, (p0, dyn0, args_dyn))
        state = eqx.combine(dyn, static)
        result = optx.RESULTS.where(state.terminate, state.result, optx.RESULTS.nonlinear_max_steps_reached)
        info = state.f_info
        return y, result, state.num_steps, info.residual, state.aux, info.jac.as_matrix()

    return run_following


def checked_starts(names, free, starts: list[dict] | None, base: dict) -> tuple[tuple[str, ...], list[dict]]:
    """The free names (default: all) and the starts completed by `base` (the small-deformation
    start), checked: known names, something to fit, and positive values for the fitted
    (log-parametrised) ones."""
    free = tuple(names) if free is None else tuple(free)
    for k in free:
        if k not in names:
            raise ValueError(f"free: unknown parameter {k!r}; this scene has {names}")
    if not free:
        raise ValueError("free: nothing to fit")
    starts = [{**base, **s} for s in (starts or [{}])]
    for s in starts:
        for k, v in s.items():
            if k not in names:
                raise ValueError(f"starts: unknown parameter {k!r}")
            if k in free and not (np.isfinite(v) and v > 0):
                raise ValueError(f"starts: {k} must be positive (fitted in logarithm), got {v!r}")
    return free, starts


@dataclasses.dataclass
class StartOutcome:
    """Where LM ended from one start (after its restarts), and what it found there."""

    start: dict[str, float]  # the start, every parameter (physical values)
    fixed_theta: jax.Array  # every parameter at the start; the free ones are replaced by exp(p)
    p: jax.Array  # the estimate of the free log-parameters
    result: optx.RESULTS  # LM's result code of its last run
    n_steps: int  # LM steps of all runs
    rho: jax.Array | np.ndarray  # residuals at the estimate (padding dropped)
    jac: jax.Array | np.ndarray  # their Jacobian in p
    aux: Any  # what the residual function returned beside the residuals, at the estimate
    ok: bool  # the forward solve succeeded at the estimate
    chi2: float  # inf where it failed
    restarts: int  # restarts made (0: the first run ended at the minimum)
    gauss_newton_step_in_se: float

    def theta(self, idx) -> np.ndarray:
        """Every parameter at the estimate (`idx`: the positions of the free ones)."""
        return np.asarray(self.fixed_theta.at[jnp.asarray(idx)].set(jnp.exp(self.p)))

    def record(self) -> dict:
        """The start's entry of a result's `starts_tried`."""
        return {
            "start": {k: float(v) for k, v in self.start.items()},
            "chi2": self.chi2,
            "steps": int(self.n_steps),
            "message": result_message(self.result),
            "ok": self.ok,
        }


def multistart(
    run,
    starts: list[dict],
    names,
    free,
    args_of: Callable,
    *,
    restarts: int,
    ok_of: Callable,
    trim: Callable,
    update: Callable | None = None,
    retry_failed: bool = True,
) -> tuple[StartOutcome, list[StartOutcome]]:
    """LM (`run`, from `lm_runner`) from every start, each restarted up to `restarts` times while
    the Gauss–Newton step at its estimate exceeds `GN_STEP_LIMIT` standard errors; returns the
    outcome with the smallest chi2 and every outcome (in the order of `starts`).

    - `args_of(fixed_theta)`: LM's arguments for a start.
    - `ok_of(aux)`: whether the forward solve succeeded at the estimate.
    - `trim(rho, jac)`: the residuals and Jacobian without their padding.
    - `update(args, aux)`: the arguments of the next restart after a successful solve (the warm
      state of continuation).
    - `retry_failed`: restart also where the forward solve failed at the estimate."""
    best, outcomes = None, []
    for s in starts:
        fixed_theta = jnp.asarray([float(s[k]) for k in names])
        p = jnp.log(jnp.asarray([float(s[k]) for k in free]))
        args = args_of(fixed_theta)
        n_steps, attempt = 0, 0
        while True:
            p, result, k_steps, rho, aux, jac = jax.block_until_ready(run(p, args))
            ok = bool(ok_of(aux))
            if update is not None and ok:
                args = update(args, aux)
            rho, jac = trim(rho, jac)
            n_steps += int(k_steps)
            gn = gauss_newton_step_in_se(np.asarray(jac), np.asarray(rho)) if ok else math.inf
            if gn < GN_STEP_LIMIT or not (ok or retry_failed) or attempt >= restarts:
                break
            attempt += 1
        # (rho**2).sum(): the reduction of the residuals' own array type (jax or numpy)
        chi2 = float((rho**2).sum()) if ok else math.inf
        out = StartOutcome(
            start=s,
            fixed_theta=fixed_theta,
            p=p,
            result=result,
            n_steps=n_steps,
            rho=rho,
            jac=jac,
            aux=aux,
            ok=ok,
            chi2=chi2,
            restarts=attempt,
            gauss_newton_step_in_se=gn,
        )
        outcomes.append(out)
        if best is None or chi2 < best.chi2:
            best = out
    if best is None:
        raise ValueError("starts: no start to fit from")
    return best, outcomes


__all__ = ["StartOutcome", "checked_starts", "lm_runner", "multistart"]
