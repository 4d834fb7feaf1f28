r"""The floor below which a run's steady-state test cannot go, and the test that a run sits on it.

The steady event fires at $\max|\dot{\mathbf x}|<$ `steady_tol` (`events`). A discrete run cannot
bring that rate to zero at every N and tolerance; it levels off at one of two floors:

1. **The volume leak.** The interior is incompressible, so an exact Stokes solver conserves the
   volume, $\oint\mathbf u\cdot\mathbf n\,dS=\dot V=0$. The discrete boundary integral leaves a net
   flux, and a converged shape keeps moving with it: the mean normal velocity
   $q=\dot V/A$ and, with it, a non-uniform error velocity of the same size. Measured at the
   end of long runs (rtol 1e-6): $\max|\dot{\mathbf x}|/q$ = 1.5 (capsule, C = 1, N = 12,
   $q$ = 1.1e-6), 1.9 (N = 8), 2.1 (drop, N = 12, Ca_f = 0.05), 3.9 (C = 10, N = 12); removing
   the uniform normal part $q\,\mathbf n$ from $\dot{\mathbf x}$ does not lower the rate (the
   remainder is 0.5–1.3 times it), so the leak cannot be subtracted from the test, only measured.
2. **The time integrator's noise.** An adaptive explicit solver at the steady state of a stiff
   system keeps the stiff modes at the size of its error tolerance
   $\delta=\text{atol}+\text{rtol}\max|\mathbf x|$ and their rates $\lambda\delta$ in
   $\max|\dot{\mathbf x}|$: a drop at N = 16, Ca_f = 0.01 sits at 9e-7 to 1e-5 with rtol 1e-6 and
   at 9e-10 to 7e-9 with rtol 1e-9, while its volume leaks at 8e-10.

The test (`SteadyFloor.reached`), at the end time: over the last save interval $\Delta t$ the
shape moved at $s=\max_j|\mathbf x_j(t_K)-\mathbf x_j(t_{K-1})|/\Delta t$; the run is steady to
the floor when
$$s\le\max\big(\text{steady\_tol},\;K q,\;K\delta/\Delta t\big),\qquad K=10,$$
i.e. the shape moved no faster than the tolerance asks, or than the leak drives it, or by no
more than the integrator resolves, **and** it has stopped, $s\le\epsilon\,s_1$ with $s_1$ the
shape's rate over the first save interval and $\epsilon=10^{-2}$, **and** the run is resolved, its
volume drift $|V/V_0-1|$ at most $10^{-2}$, the top of the range of resolved runs (`events.VOLUME_LIMIT`).
The last two conditions keep unresolved runs out: a collapsing drop's leak is large enough to explain
any motion (22 % of the volume lost by t = 2 at N = 16) but it has not slowed down; a discocyte opened
at Ca_f = 0.1, N = 20, has slowed to its leak rate (2.1e-4, leak 1.8e-4 at t = 40) but drifted by 2 %
on the way, so its shape is the leak's, not the steady one. A run that is still relaxing or drifting,
or is not resolved, stays "end time without a steady state" (its floor is still measured).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..geometry import meridian, spectral

# The factor K of the test. Measured at the end of leak-dominated runs (t = 100 to 200, saves every
# 10 t_H), s/q = 1.5 to 4.0 (capsules at C = 1 and 10, N = 8 to 16; drops at N = 12 and 16, Ca_f = 0.05;
# a drop at N = 16 with rtol 1e-9); in the noise-dominated ones s*dt/delta = 1.2 to 3.4 (drops at
# N = 12 and 16, Ca_f = 0.01, rtol 1e-6). K = 10 keeps a margin above both.
FLOOR_FACTOR = 10.0
# epsilon: s/s_1 was 2e-7 to 3e-3 on the floor in those runs and 9.5e-3 for the drop at N = 12,
# Ca_f = 0.05, whose volume leaks by 5 % in 130 t_H; 0.26 to 0.88 in runs still moving (a capsule and
# a drop relaxing at t = 3, a drop collapsing at N = 16)
SLOWDOWN = 1e-2
# resolved runs drift by 1e-5 to 1e-2 (`events.VOLUME_LIMIT`); of the runs on the floor above, 7.0e-4
# (capsule, C = 1, N = 12, t = 200), 2e-5 and 6e-7 (drops at N = 12 and 16, Ca_f = 0.01); 2.3e-2 (C = 1,
# N = 8), 3.8e-2 (drop, N = 12, Ca_f = 0.05, t = 100) and 2.1e-2 (discocyte, Ca_f = 0.1, N = 20) are not resolved
RESOLVED_DRIFT = 1e-2


class SteadyFloor(eqx.Module):
    r"""What a run's end state says about the floor of its steady-state test.

    **Fields:**

    - `rate`: $\max|\dot{\mathbf x}|$ at the end state, the steady event's rate.
    - `leak_rate`: the volume-leak rate $|\dot V|/A$ (the mean normal velocity; zero for an
      exact Stokes solver).
    - `shape_rate`: $s$, the largest node displacement over the last save interval by its
      length (NaN when the run saved no earlier state).
    - `noise_rate`: $\delta/\Delta t$, the time integrator's tolerance over that interval.
    - `start_rate`: $s_1$, the shape's rate over the first save interval.
    - `volume_drift`: $|V/V_0-1|$ at the end, $V_0$ the volume at the start.

    A field is NaN where the run saved too few states to measure it.
    """

    rate: Float[ArrayLike, ""]
    leak_rate: Float[ArrayLike, ""]
    shape_rate: Float[ArrayLike, ""]
    noise_rate: Float[ArrayLike, ""]
    start_rate: Float[ArrayLike, ""]
    volume_drift: Float[ArrayLike, ""]

    def _host(self) -> tuple[float, float, float, float, float, float]:
        rate, leak, shape, noise, start, drift = (
            float(np.asarray(jax.device_get(v)))
            for v in (self.rate, self.leak_rate, self.shape_rate, self.noise_rate, self.start_rate, self.volume_drift)
        )
        return rate, leak, shape, noise, start, drift

    def reached(self, steady_tol: float) -> bool:
        """Whether the run, ended at its end time, sits on the floor (the module's test): False
        where a rate is not measured (fewer than three saved times) or the end rate is below
        `steady_tol` (the steady event's business)."""
        rate, leak, shape, noise, start, drift = self._host()
        if not all(math.isfinite(v) for v in (rate, leak, shape, noise, start, drift)) or rate < steady_tol:
            return False
        explained = shape <= max(steady_tol, FLOOR_FACTOR * leak, FLOOR_FACTOR * noise)
        return explained and shape <= SLOWDOWN * start and drift <= RESOLVED_DRIFT

    def cause(self) -> str:
        """Which floor the rate sits on: the volume leak when the end rate is within `FLOOR_FACTOR`
        of it, else the time integration's noise."""
        rate, leak, *_ = self._host()
        return "the volume leak" if rate <= FLOOR_FACTOR * leak else "the time integration's noise (rtol, atol)"

    def message(self, steady_tol: float) -> str:
        """The diagnosis of a run on the floor, with the numbers."""
        rate, leak, shape, *_ = self._host()
        moved = f"; the shape moved at {shape:.2g} over the last save interval" if math.isfinite(shape) else ""
        fix = "a larger N lowers it" if self.cause() == "the volume leak" else "smaller rtol and atol lower it"
        return (
            f"steady to the discretisation floor {rate:.2g} of max |dx/dt|, set by {self.cause()} "
            f"(volume-leak rate {leak:.2g}{moved}); steady_tol {steady_tol:g} is below it: {fix}, "
            f"or a steady_tol above {rate:.2g} stops the run there"
        )

    def attrs(self) -> dict[str, float]:
        """The measured numbers (the finite ones), for a result file's attributes."""
        rate, leak, shape, noise, start, drift = self._host()
        named = {
            "steady_floor": rate,
            "volume_leak_rate": leak,
            "shape_rate": shape,
            "integrator_noise_rate": noise,
            "shape_rate_first_interval": start,
            "volume_drift_total": drift,
        }
        return {k: v for k, v in named.items() if math.isfinite(v)}


def applies(model) -> bool:
    """Whether the floor test applies to `model`'s runs: not in an AC field integrated in time
    (`electric.omega` set, not `periodic`), whose shape oscillates and may return to itself over a
    save interval. Decided from the model's structure, never from a traced value."""
    electric = model.electric
    return electric is None or electric.dc or electric.periodic


def _leak_rate(r: Float[Array, " n1"], y: Float[Array, " n1"], u_r: Float[Array, " n1"], u_y: Float[Array, " n1"]):
    r"""$|\oint\mathbf u\cdot\mathbf n\,dS|/A$ with $dS=2\pi r s_\theta d\theta$ (spectral weights)."""
    geo = meridian.geometry(r, y)
    w = 2.0 * jnp.pi * jnp.asarray(spectral.odd_integral_weights(geo.n)) * geo.r * geo.s_t
    return jnp.abs(jnp.sum(w * (u_r * geo.n_r + u_y * geo.n_y))) / jnp.sum(w)


def _moved(a, b) -> Float[Array, ""]:
    """The largest node displacement between the states `a` and `b`."""
    return jnp.maximum(jnp.max(jnp.abs(b.r - a.r)), jnp.max(jnp.abs(b.y - a.y)))


def measure(
    vector_field, t0, state0, ts: Float[Array, " k"], states, t_final, state_final, rtol: float, atol: float
) -> SteadyFloor:
    """The `SteadyFloor` of a solve from (`t0`, `state0`) to (`t_final`, `state_final`), traceable:
    `vector_field(t, state, None)` at the end state, the last saved state before `t_final` in
    (`ts`, `states`) for the shape's rate, the first one for its rate at the start."""
    v = vector_field(t_final, state_final, None)
    rate = jnp.max(jnp.stack([jnp.max(jnp.abs(a)) for a in jax.tree.leaves(v)]))
    leak = _leak_rate(state_final.r, state_final.y, v.r, v.y)
    earlier = jnp.isfinite(ts) & (ts < t_final * (1.0 - 1e-12) - 1e-12)
    k = jnp.argmax(jnp.where(earlier, ts, -jnp.inf))
    dt = jnp.where(jnp.any(earlier), t_final - ts[k], jnp.nan)
    first = jax.tree.map(lambda a: a[0], states)
    dt1 = jnp.where(jnp.any(earlier) & (ts[0] > t0), ts[0] - t0, jnp.nan)
    size = jnp.maximum(jnp.max(jnp.abs(state_final.r)), jnp.max(jnp.abs(state_final.y)))
    last = jax.tree.map(lambda a: a[k], states)
    volume = meridian.volume(meridian.geometry(state_final.r, state_final.y))
    volume0 = meridian.volume(meridian.geometry(state0.r, state0.y))
    return SteadyFloor(
        rate=rate,
        leak_rate=leak,
        shape_rate=_moved(last, state_final) / dt,
        noise_rate=(atol + rtol * size) / dt,
        start_rate=_moved(state0, first) / dt1,
        volume_drift=jnp.abs(volume / volume0 - 1.0),
    )


def from_record(
    times: np.ndarray,
    r: np.ndarray,
    y: np.ndarray,
    volume: np.ndarray,
    area: np.ndarray,
    speed: np.ndarray,
    rtol: float,
    atol: float,
) -> SteadyFloor:
    r"""The `SteadyFloor` from a run's stored snapshots (host NumPy, nothing compiled): times, node
    positions, volumes (the first the start's) and areas (the leak rate is $|V_K-V_{K-1}|/(A_K\Delta t)$) and the node
    speed $\max|\dot{\mathbf x}|$ (`speed`, already times $k_f$), each along the run's times."""
    nan = float("nan")
    if len(times) < 3 or not (times[-1] > times[-2] and times[1] > times[0]):
        return SteadyFloor(
            rate=float(speed[-1]), leak_rate=nan, shape_rate=nan, noise_rate=nan, start_rate=nan, volume_drift=nan
        )
    dt, dt1 = float(times[-1] - times[-2]), float(times[1] - times[0])

    def moved(a, b):
        return float(max(np.max(np.abs(r[b] - r[a])), np.max(np.abs(y[b] - y[a]))))

    size = float(max(np.max(np.abs(r[-1])), np.max(np.abs(y[-1]))))
    return SteadyFloor(
        rate=float(speed[-1]),
        leak_rate=float(abs(volume[-1] - volume[-2]) / (area[-1] * dt)),
        shape_rate=moved(-2, -1) / dt,
        noise_rate=(atol + rtol * size) / dt,
        start_rate=moved(0, 1) / dt1,
        volume_drift=float(abs(volume[-1] / volume[0] - 1.0)),
    )


__all__ = ["FLOOR_FACTOR", "RESOLVED_DRIFT", "SLOWDOWN", "SteadyFloor", "applies", "from_record", "measure"]
