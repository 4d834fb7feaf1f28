r"""Accuracy-driven resolution: the number of intervals $N$ and the time tolerances from a stated
accuracy of the shape, refined during a run.

A resolved meridian's sine/cosine coefficients decay exponentially, $|c_k|\sim e^{-\sigma k}$, so
the relative size of the top quarter of its spectrum (`geometry.spectral.spectral_tail`,
$\tau=\max_{k>3N/4}|c_k|/\max_k|c_k|$) estimates the truncation error of the shape; and a
discretisation that leaks volume at the rate $\dot V/V$ moves the shape radially by
$\frac13\,\delta V/V$. On the main job (docs: benchmarks/reports/convergence_discocyte.md) the
tail at $N=32$, $3\cdot10^{-3}$, matches the shape error against $N=96$, $3.2\cdot10^{-3}$, and the
volume lost by the steady state, $5\cdot10^{-3}$, gives $1.7\cdot10^{-3}$.

The tail estimates the truncation of the present shape; the error a snapshot carries from earlier
(the phase of a transient) adds to it, and outlasts the tail once the shape relaxes: on the main job
at $N=64$ the largest error against $N=96$, $7.4\cdot10^{-4}$ at $t=16$, is 3.1 times the largest
tail, $2.4\cdot10^{-4}$ (and 24 times the tail at $t=20$). So the target asks for $4\tau\le a$ at
every snapshot (`ERROR_PER_TAIL`), and the accuracy reported is 4 times the largest tail of the run.
`AccuracyTarget(accuracy)` asks for both estimates to stay below `accuracy` ($a$):

- **start**: the smallest $N$ of `LADDER` (at least `min_n`) whose rest shape has $\tau\le a/4$
  (room for the deformation to come);
- **tolerances**: $\mathrm{rtol}\le a/100$, $\mathrm{atol}\le10^{-4}a$ (the main job's defaults at
  $a=10^{-4}$), and the steady test's node speed $\le a/20$: a steady state relaxing at a rate
  $\lambda$ is then within $a/(20\lambda)\le a$ of its limit for $\lambda\ge0.05/t_H$;
- **refine**: after a segment $[t_0,t_1]$ whose end state has $4\tau>a$, or whose volume changed by
  more than $3a\,(t_1-t_0)/t_{end}$ (a leak that, kept up to $t_{end}$, moves the shape by $a$), or
  that stopped on a resolution failure (`RESOLUTION_STOPS`), the segment is
  integrated again from $t_0$ at a larger $N$: the next rung, or further where the spectrum's decay
  rate says so ($N'=N\ln(a/2)/\ln\tau$ from $\tau\approx e^{-\sigma\,3N/4}$). The state is carried
  over on its spectral interpolant (`capsule.resample_state`, exact for refinement).

The run records every refinement, the resolution of each snapshot and the accuracy it reached; at
`max_n` it goes on and says the target was not reached. Coarsening is not done.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from .._checks import N_MAX, N_MIN, check_integer, check_range
from ..geometry import spectral
from .options import SolveOptions
from .status import Status

# the resolutions a run moves through (an even N; ratios 4/3-3/2: few compiles, little overshoot)
LADDER = (8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256)
# stops that an under-resolved membrane causes (a buckle below the node spacing tangles the mesh or
# leaks volume; an unresolved mode grows without bound)
RESOLUTION_STOPS = (Status.mesh_tangled, Status.volume_lost, Status.resolution_lost, Status.nonfinite_state)
REST_MARGIN = 0.25  # the rest shape's tail at the start, in units of the accuracy
# the shape error per unit of the largest tail so far: 3.1 on the main job at N = 64 against N = 96
# (7.4e-4 at t = 16 against 2.4e-4), the error carried from earlier (a transient's phase) adding to
# the present truncation
ERROR_PER_TAIL = 4.0
RTOL_FRACTION = 1e-2
ATOL_FRACTION = 1e-4
STEADY_FRACTION = 0.05


def shape_tail(r, y) -> float:
    """$\\tau$ of a meridian: the larger of $r$'s (odd) and $y$'s (even) spectral tails."""
    return float(spectral.meridian_tail(r, y))


@dataclasses.dataclass(frozen=True)
class AccuracyTarget:
    """A stated accuracy of the shape (relative to the cell's size) and how $N$ may grow to meet it.

    **Fields:** `accuracy` in [1e-10, 0.1]; `max_n` the largest $N$ (even, in [`min_n`, 256]);
    `min_n` the smallest start (even, >= 8)."""

    accuracy: float
    max_n: int = N_MAX
    min_n: int = 16

    def __post_init__(self):
        check_range("run.accuracy", self.accuracy, 1e-10, 0.1)
        check_integer("run.min_n", self.min_n, N_MIN, N_MAX, even=True)
        check_integer("run.max_n", self.max_n, self.min_n, N_MAX, even=True)

    def rungs(self) -> tuple[int, ...]:
        """The ladder between `min_n` and `max_n`, both included."""
        inner = tuple(n for n in LADDER if self.min_n < n < self.max_n)
        return (self.min_n, *inner, self.max_n) if self.max_n > self.min_n else (self.min_n,)

    def start(self, rest_at: Callable[[int], tuple[np.ndarray, np.ndarray]]) -> int:
        """The first rung whose rest shape `rest_at(n) -> (r, y)` has a tail below `REST_MARGIN * accuracy`
        (`max_n` if none does)."""
        for n in self.rungs():
            if shape_tail(*rest_at(n)) <= REST_MARGIN * self.accuracy:
                return n
        return self.max_n

    def tolerances(self, options: SolveOptions) -> SolveOptions:
        """`options` with rtol, atol and the steady test tightened to what the accuracy needs (never loosened)."""
        a = self.accuracy
        steady = None if options.steady_tol is None else min(options.steady_tol, STEADY_FRACTION * a)
        return dataclasses.replace(
            options,
            rtol=min(options.rtol, RTOL_FRACTION * a),
            atol=min(options.atol, ATOL_FRACTION * a),
            steady_tol=steady,
        )

    def exceeded(self, tail: float, volume_change: float, span: float, t_end: float) -> str | None:
        r"""Why a segment of length `span` (of a run to `t_end`) missed the target, or None: its end
        state's spectral tail above the accuracy / `ERROR_PER_TAIL`, or its relative volume change $|\Delta V/V|$ above
        $3a\cdot$ `span`/`t_end` (a leak at that rate moves the shape by $a$ over the whole run)."""
        a = self.accuracy
        if not math.isfinite(tail) or ERROR_PER_TAIL * tail > a:
            return f"spectral tail {tail:.2g} > accuracy {a:g} / {ERROR_PER_TAIL:g}"
        budget = 3.0 * a * span / t_end
        if not math.isfinite(volume_change) or abs(volume_change) > budget:
            return f"volume changed by {abs(volume_change):.2g} in {span:.3g} (budget {budget:.2g} at this rate)"
        return None

    def refined(self, n: int, tail: float) -> int | None:
        """The next $N$ after `n`: the next rung, or the rung the spectrum's decay asks for if larger
        ($N\\ln(a/2)/\\ln\\tau$, capped at twice `n`); None at `max_n`."""
        above = [m for m in self.rungs() if m > n]
        if not above:
            return None
        want = above[0]
        if 0.0 < tail < 1.0 and math.isfinite(tail):
            want = max(want, min(2 * n, math.ceil(n * math.log(self.accuracy / 2) / math.log(tail))))
        return next((m for m in above if m >= want), above[-1])

    def estimate(self, tails: np.ndarray, volume_drift: float) -> float:
        """The accuracy a run reached: `ERROR_PER_TAIL` times the largest tail of its snapshots (each at
        the $N$ it was integrated at) or a third of its volume drift, whichever is larger."""
        return float(max(ERROR_PER_TAIL * np.max(tails), abs(volume_drift) / 3.0))

    def attrs(self) -> dict:
        return {"accuracy_target": self.accuracy, "accuracy_max_n": self.max_n}


__all__ = ["LADDER", "RESOLUTION_STOPS", "AccuracyTarget", "shape_tail"]
