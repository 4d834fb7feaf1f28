r"""Noise statistics of the residuals at an estimate: the edge noise they imply, their correlation
along the contour, the Gauss–Newton step that tells whether a fit has reached its minimum, what
the Fisher information says the data determine, and a score test of the parameters held fixed.

The residuals $\rho_i$ are normal distances in units of the edge noise $\sigma$, so with
independent noise $(J^TJ)^{-1}$ is the covariance of the log-parameters; edges extracted from
images have noise correlated over a few pixels, which `residual_correlation_factor` measures.
Where the user gives no $\sigma$ the fit runs with a nominal one (`nominal_edge_noise_um`) and
$\sigma$ is estimated from the residuals, $\hat\sigma^2=\sigma^2\chi^2/(M-k)$
(`edge_noise_from_residuals`). `NoiseModel` holds the choices, with the one set of defaults of
`inverse.fit.fit`, `inverse.batch.fit_many` and `capjax fit`.

References: Seber & Wild, *Nonlinear Regression* (1989), §2.1 (the covariance and
$\hat\sigma^2$), §5.9 (the Lagrange-multiplier, i.e. score, test); Rao, Proc. Camb. Phil. Soc.
44, 50 (1948); Geyer, Stat. Sci. 7, 473 (1992) (the integrated autocorrelation).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import special

GN_STEP_LIMIT = 0.1  # a converged fit's Gauss-Newton step, in standard errors of each parameter
CORRELATION_FACTOR_LIMIT = 1.3  # warn when correlated residuals make the standard errors this much too small


def residual_correlation_factor(rho: np.ndarray, max_lag: int = 25) -> float:
    r"""Variance inflation of a least-squares estimate by residuals correlated along the meridian,
    $f=\sqrt{1+2\sum_{k\ge1}\hat\rho_k}$: the integrated autocorrelation, as in an effective sample
    size, summed while positive (Geyer 1992's initial positive sequence), at most `max_lag`.
    About 1 for independent edge noise; 1.2-2.2 for edges extracted from images, whose noise is
    correlated over a few pixels (benchmarks/reports/inverse_recovery.md), where the nominal
    standard errors are too small by about f."""
    x = np.asarray(rho, float) - np.mean(rho)
    c0 = float(np.dot(x, x))
    if c0 == 0.0:
        return 1.0
    tot = 1.0
    for k in range(1, min(max_lag, x.size - 1) + 1):
        ck = float(np.dot(x[:-k], x[k:])) / c0
        if ck <= 0:
            break
        tot += 2.0 * ck
    return math.sqrt(tot)


def normalisation_map(r, y, weights) -> tuple[np.ndarray, np.ndarray]:
    r"""How the observation's own scaling and centring carry the edge noise into every point.

    An observation is divided by its equivalent radius $a=(3V/4\pi)^{1/3}$ and centred on its volume
    centroid $y_c$, both taken from the same noisy outline (`observe.meridian_from_contour`). A
    normal displacement $\epsilon_j$ of the point $j$ (arc $ds_j$, units of $a$) changes
    $\ln a$ by $\tfrac13\delta V/V=\tfrac12 r_j\,ds_j\,\epsilon_j$ and $y_c$ by
    $\tfrac32 r_j y_j\,ds_j\,\epsilon_j$ ($V=4\pi/3$), which move every point $i$ normally by
    $-(\mathbf x_i\cdot\mathbf n_i)\,\delta\ln a-n_{y,i}\,\delta y_c$. So the noise of the
    residuals $\rho_i=\sqrt{w_i}\,d_i/\sigma$ is $(I-UV^T)$ times the independent noise the
    covariance $(J^TJ)^{-1}$ assumes, with
    $$U=\bigl[\sqrt{w_i}\,\mathbf x_i\cdot\mathbf n_i,\ \sqrt{w_i}\,n_{y,i}\bigr],\qquad
    V=\bigl[\tfrac12 r_j\,ds_j,\ \tfrac32 r_jy_j\,ds_j\bigr]/\sqrt{w_j}$$
    and the covariance of the estimate is $GG^T$ with $G=(J^TJ)^{-1}J^T(I-UV^T)$. On an elongated
    cell this is not small: the scaling's pattern $\mathbf x\cdot\mathbf n$ is the deformation's
    (the extensional RBC at 0.34 µm/px, 20 noise draws at one position: the outline's scatter along
    the deformation mode is 1.40 +- 0.22 times what independent noise with the correlation factor
    predicts; with the map, 1.19 times).

    `r`, `y`: the observed points (units of $a$, north to south pole), `weights` their arc-length
    weights (mean 1). Returns (U, V), each (M, 2)."""
    r, y, w = (np.asarray(v, dtype=float) for v in (r, y, weights))
    seg = np.hypot(np.diff(r), np.diff(y))
    ds = np.zeros(r.size)
    ds[:-1] += 0.5 * seg
    ds[1:] += 0.5 * seg
    tr, ty = np.gradient(r), np.gradient(y)
    norm = np.maximum(np.hypot(tr, ty), 1e-300)
    nr, ny = -ty / norm, tr / norm  # outward, the meridian running from the north to the south pole
    root = np.sqrt(np.maximum(w, 1e-300))
    u = np.column_stack([root * (r * nr + y * ny), root * ny])
    v = np.column_stack([0.5 * r * ds, 1.5 * r * y * ds]) / root[:, None]
    return u, v


def halves_autocovariance(e: np.ndarray, max_lag: int = 25) -> np.ndarray:
    r"""Autocovariance $\hat c_k=\frac1{n-k}\sum_i e_ie_{i+k}$ of the halves' noise sample $e$ along the
    meridian (`Observation.halves` in residual units), for $k=0..K-1$ with $K$ the first lag where it is
    not positive (at most `max_lag`), as in `residual_correlation_factor`. The points within $K$ of
    either pole are left out: there the two halves are traced in the same pixels and meet, so their
    difference misses the noise they share."""
    e = np.asarray(e, dtype=float)

    def acov(x):
        c = [float(x @ x) / x.size]
        for k in range(1, min(max_lag, x.size - 2) + 1):
            ck = float(x[:-k] @ x[k:]) / (x.size - k)
            if ck <= 0.0:
                break
            c.append(ck)
        return np.array(c)

    c = acov(e[1:-1])
    inner = e[c.size : e.size - c.size]
    return acov(inner) if inner.size > 3 * c.size else c


def halves_covariance(g: np.ndarray, e: np.ndarray, max_lag: int = 25) -> np.ndarray:
    r"""Covariance $G\hat\Sigma G^T$ of a linear estimate $G\epsilon$ ($G$: k x M, in residual units)
    with $\hat\Sigma_{ij}=\hat c_{|i-j|}$ the stationary covariance of the halves' noise sample $e$
    (`halves_autocovariance`).

    The averaged meridian is the mean of the contour's two halves and `Observation.halves` half their
    difference; for halves with independent noise of the same law the two have the same covariance,
    so $e$ measures the noise of the data without a model: no misfit, no absorption of the residuals
    by the fitted parameters (which biases the residuals' own correlation low along the smooth modes a
    modulus is read from), and the covariance of the pixel-locking error of the edges as well as
    the pixel noise. What it does not see: noise the two halves share (the same image rows at the
    poles, a tilted axis) and a real asymmetry of the cell (which it counts as noise)."""
    g = np.asarray(g, dtype=float)
    c = halves_autocovariance(e, max_lag)
    cov = c[0] * (g @ g.T)
    for k in range(1, c.size):
        x = g[:, :-k] @ g[:, k:].T
        cov += c[k] * (x + x.T)
    return cov


def gauss_newton_step_in_se(jac: np.ndarray, rho: np.ndarray) -> float:
    r"""How far the Gauss–Newton step $dp=-(J^TJ)^{-1}J^T\rho$ goes, in standard errors (0 at a minimum):
    $\max_i|dp_i|/se_i$, over the directions the data determine. With $J=U\Sigma V^T$ the step along
    the principal direction $v_k$ is $u_k^T\rho$ of its standard error; directions whose
    $\sigma_k^2$ is below $\sigma_{max}^2/$`FISHER_CONDITION_LIMIT` (a parameter the data do not determine,
    `Identifiability`) are left out: their step is round-off, and it would leak into the others
    through the inverse of a numerically singular $J^TJ$."""
    try:
        u, sv, vt = np.linalg.svd(jac, full_matrices=False)
    except np.linalg.LinAlgError:
        return math.inf
    if not (sv.size and sv[0] > 0 and np.all(np.isfinite(sv))):
        return math.inf
    keep = sv**2 >= sv[0] ** 2 / FISHER_CONDITION_LIMIT
    if np.all(keep):  # the per-parameter form of the docstring
        cov = vt.T @ np.diag(sv**-2) @ vt
        dp = -cov @ (jac.T @ rho)
        return float(np.max(np.abs(dp) / np.sqrt(np.maximum(np.diag(cov), 1e-300))))
    return float(np.max(np.abs(u[:, keep].T @ rho)))


# the nominal edge noise of a fit without a given sigma_edge is at least this fraction of the
# radius (4 nm on a 4 µm cell: below any optical edge detector's noise; it only keeps the misfit
# finite for a noise-free contour, whose residuals then set the estimate)
EDGE_NOISE_FLOOR = 1e-3
SIGMA_MISMATCH_FACTOR = 3.0  # warn when a given sigma_edge and the residuals' estimate differ by more than this
# a parameter whose log has a larger standard error is not determined by the data: its 95 %
# interval then spans more than a factor exp(2 x 1.96 x 0.5) = 7 (for C: the data cannot tell
# C = 1 from C = 7, i.e. whether the membrane nearly conserves its area), and the quadratic model
# of the misfit behind the standard error no longer holds over the interval
LOG_STDERR_LIMIT = 0.5
# J^T J with a larger condition number is numerically singular for this fit: the Jacobian of an
# implicit steady state is accurate to about the Newton acceptance tolerance eps = 1e-7 (the
# scenes' root_tol), which moves the smallest singular value of J by up to eps sqrt(kappa)
# times itself; at kappa = 1e10 that is 1 %, beyond it the weakest direction's error bar is not
# trustworthy
FISHER_CONDITION_LIMIT = 1e10
SCORE_TEST_LEVEL = 0.01  # false-alarm probability of the score test of the fixed parameters


@dataclasses.dataclass(frozen=True)
class NoiseModel:
    """How the standard errors treat the edge noise; `DEFAULT_NOISE` holds the one set of defaults
    of `inverse.fit.fit`, `inverse.batch.fit_many` and `capjax fit`.

    - `scale_by_residuals`: multiply the covariance by $\\chi^2/(M-k)$, i.e. estimate $\\sigma$
      from the residuals. None (default): exactly when the observation's sigma_edge was not given.
    - `correlated_noise`: multiply the covariance by $f^2$ (`residual_correlation_factor`). None
      (default): where it is needed, $f>$ `CORRELATION_FACTOR_LIMIT`."""

    scale_by_residuals: bool | None = None
    correlated_noise: bool | None = None

    def __post_init__(self):
        for name in ("scale_by_residuals", "correlated_noise"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"{name}: True, False or None (where needed), got {v!r}")

    def scales(self, sigma_given: bool) -> bool:
        """Whether the covariance is scaled by chi2/(M-k) for an observation whose sigma was (not) given."""
        return (not sigma_given) if self.scale_by_residuals is None else bool(self.scale_by_residuals)

    def inflates(self, factor: float) -> bool:
        """Whether the covariance is multiplied by f^2 for residuals of correlation factor `factor`."""
        if self.correlated_noise is None:
            return bool(factor > CORRELATION_FACTOR_LIMIT)
        return bool(self.correlated_noise)


DEFAULT_NOISE = NoiseModel()


def nominal_edge_noise_um(asymmetry_um: float, radius_um: float, points_per_bin: float = 1.0) -> float:
    r"""The edge noise a fit without a given $\sigma_{edge}$ starts from: $\sigma_0=\max(\sqrt{2b}\,A,
    \ 10^{-3}a)$ with $A$ the observation's `asymmetry_um` (rms difference of the two halves / 2,
    model-free: $A\approx\sigma_{edge}/\sqrt2$ for independent edge noise), $b$ the contour points
    averaged per binned point, and the floor `EDGE_NOISE_FLOOR` of the radius $a$.

    Measured on `synthetic_contour`s ($P_2$ shape, 20 draws each): $A\sqrt2/\sigma_{edge}$ = 0.89-1.15
    where the noise is at most 0.1 of the point spacing, rising to 1.5-4 for dense contours (noise
    0.1-0.3 of the spacing: the two halves' arc lengths then differ, so they are compared at
    shifted points). Only a start: the fit estimates $\sigma$ from its residuals
    (`edge_noise_from_residuals`), which a shift along the curve does not change."""
    return float(max(math.sqrt(2.0 * points_per_bin) * asymmetry_um, EDGE_NOISE_FLOOR * radius_um))


def edge_noise_from_residuals(chi2: float, m: int, k: int, sigma_edge_um: float) -> float:
    r"""$\hat\sigma=\sigma\sqrt{\chi^2/(M-k)}$: the edge noise the residuals at an estimate imply
    ($M$ residuals in units of $\sigma$, $k$ fitted parameters; Seber & Wild 1989, §2.1)."""
    return float(sigma_edge_um * math.sqrt(chi2 / max(m - k, 1)))


def _combination(coef: np.ndarray, names) -> str:
    """`log a - 0.31 log b` for the coefficients `coef` (largest one first, normalised to 1)."""
    order = sorted(range(len(names)), key=lambda i: -abs(coef[i]))
    text = ""
    for i in order:
        c = float(coef[i])
        if abs(c) < 0.005:
            continue
        mag = "" if abs(abs(c) - 1.0) < 5e-3 else f"{abs(c):.2g} "
        sign = ("-" if c < 0 else "") if not text else (" - " if c < 0 else " + ")
        text += f"{sign}{mag}log {names[i]}"
    return text


@dataclasses.dataclass
class Identifiability:
    r"""What the Fisher information $I=J^TJ$ (in log-parameters) says the data determine: its
    condition number $\kappa=\lambda_{max}/\lambda_{min}$, its eigen-directions (from the best to the
    worst determined; each a combination $c^T\log\theta$ with its largest coefficient 1, and the
    standard error of that combination, $\sqrt{s/\lambda}/\max|v|$ with $s$ the covariance scale),
    and the parameters the data do not determine, with the reason (`LOG_STDERR_LIMIT`,
    `FISHER_CONDITION_LIMIT`)."""

    names: tuple[str, ...]
    condition_number: float
    directions: list[dict]
    not_determined: dict[str, str]

    @classmethod
    def of(cls, jac: np.ndarray, names, variance_scale: float = 1.0) -> "Identifiability":
        """From the residual Jacobian `jac` (M x k, in the log-parameters `names`) and the factor
        `variance_scale` of the covariance (chi2/(M-k) and f^2 where they apply)."""
        names = tuple(names)
        jac = np.asarray(jac, float)
        lam, vec = np.linalg.eigh(jac.T @ jac)  # ascending
        lam, vec = lam[::-1], vec[:, ::-1]
        top = float(lam[0]) if lam.size else 0.0
        kappa = float(top / lam[-1]) if lam.size and lam[-1] > 0 else math.inf
        directions = []
        for j in range(lam.size):
            v = vec[:, j]
            big = int(np.argmax(np.abs(v)))
            coef = v / v[big]
            se = math.sqrt(variance_scale / lam[j]) / abs(v[big]) if lam[j] > 0 else math.inf
            directions.append(
                {
                    "combination": _combination(coef, names),
                    "coefficients": {n: float(c) for n, c in zip(names, coef)},
                    "rel_stderr": se,
                }
            )
        bad: dict[str, str] = {}
        inv_lam = np.array([1.0 / v if v > 0 else math.inf for v in lam])
        marginal = [math.sqrt(variance_scale * float(np.sum(vec[i] ** 2 * inv_lam))) for i in range(lam.size)]
        for name, se in zip(names, marginal):
            if not se <= LOG_STDERR_LIMIT:
                span = math.exp(2 * 1.96 * se) if se < 50 else math.inf
                bad[name] = (
                    f"the standard error of log {name} is {se:.2g} > {LOG_STDERR_LIMIT:g} (its 95 % interval "
                    f"spans a factor {span:.3g})"
                )
        if lam.size and not kappa <= FISHER_CONDITION_LIMIT:
            weak = names[int(np.argmax(np.abs(vec[:, -1])))]
            bad.setdefault(
                weak,
                f"the Fisher information J^T J is numerically singular (condition number {kappa:.2g} > "
                f"{FISHER_CONDITION_LIMIT:.0e}) along {directions[-1]['combination']}",
            )
        return cls(names=names, condition_number=kappa, directions=directions, not_determined=bad)

    def lines(self) -> list[str]:
        """`the data determine log Ca_f + 0.05 log C to 0.4 %` for each direction, best first."""
        out = [f"Fisher information J^T J: condition number {self.condition_number:.3g}"] if len(self.names) > 1 else []
        for d in self.directions:
            se = d["rel_stderr"]
            how = f"to {100 * se:.2g} %" if se < 1 else (f"to a factor {math.exp(se):.3g}" if se < 50 else "not at all")
            out.append(f"the data determine {d['combination']} {how}")
        return out

    def to_dict(self) -> dict:
        return {
            "fisher_condition_number": self.condition_number,
            "directions": self.directions,
            "not_determined": self.not_determined,
            "limits": {"log_stderr": LOG_STDERR_LIMIT, "fisher_condition_number": FISHER_CONDITION_LIMIT},
        }


@dataclasses.dataclass
class ScoreTest:
    r"""Score (Rao, Lagrange-multiplier) test of parameters held fixed, at the estimate of the others.

    With $X=[J_{free}\ J_{fixed}]$ the residual Jacobian in all log-parameters and $\rho$ the
    residuals at the restricted estimate (where $J_{free}^T\rho=0$), the score is $U=X^T\rho$ and
    $S=U^T(X^TX)^{-1}U=\|\rho\|^2-\|\rho'\|^2$, the decrease of $\chi^2$ that one Gauss–Newton step in all
    parameters predicts ($\rho'=\rho+X\delta$ its linearised residuals); less, away from the
    restricted minimum, the decrease a step in the free parameters alone predicts. With $\sigma^2$ estimated from
    $\rho'$ (the alternative's residuals, so a systematic misfit does not hide itself),
    $F=\frac{S/q}{s'^2 g}$, $s'^2=\|\rho'\|^2/(M-k-q)$, follows $F(q, (M-k-q)/g)$ under the null for a
    linear model with Gaussian noise (exact for $g=1$), and about that for a nonlinear one near its
    estimate (Seber & Wild 1989, §5.9). $g=f'^2$, with $f'$ the correlation factor of $\rho'$, where the
    `NoiseModel` inflates (correlated edge noise inflates the score's variance by about $f^2$ and
    leaves about $M/f^2$ independent residuals); $g=1$ otherwise. Measured false-alarm rates at the 1 %
    level (tests/test_inverse_noise.py, a linear model, 2000 draws): 1.0 % for independent noise;
    AR(1) noise ($\phi$ = 0.5 / 0.8) 1.4 / 2.0 % with M = 300 residuals, 2.8 / 5.5 % with M = 80
    ($f'$ from few residuals is biased low), against 13 % without the correction."""

    fixed: dict[str, float]  # the parameters held fixed and their values
    statistic: float  # F
    p_value: float
    chi2_drop: float  # S, in the fit's noise units
    correlation_factor_fixed: float  # f of the residuals at the estimate
    correlation_factor_free: float  # f' of the residuals after the Gauss–Newton step in all parameters
    one_step: dict[str, float]  # the fixed parameters after that step
    level: float = SCORE_TEST_LEVEL

    @property
    def contradicted(self) -> bool:
        """Whether the data contradict the fixed values at the test's level."""
        return bool(self.p_value < self.level)

    @classmethod
    def of(cls, rho, jac_free, jac_fixed, fixed: dict, noise: NoiseModel = DEFAULT_NOISE, level=SCORE_TEST_LEVEL):
        """`rho` (M) and `jac_free` (M x k) at the restricted estimate; `jac_fixed` (M x q): the
        residuals' derivative in the log of each fixed parameter there; `fixed`: their values."""
        rho = np.asarray(rho, float)
        x = np.hstack([np.asarray(jac_free, float), np.asarray(jac_fixed, float)])
        m, kq = x.shape
        q = kq - np.asarray(jac_free).shape[1]
        delta = np.linalg.lstsq(x, -rho, rcond=None)[0]
        after = rho + x @ delta
        # less what a step in the free parameters alone would gain (0 at the restricted minimum):
        # the statistic of the nested linearised models wherever the estimate stopped
        free_only = rho + x[:, : kq - q] @ np.linalg.lstsq(x[:, : kq - q], -rho, rcond=None)[0] if kq > q else rho
        drop = float(free_only @ free_only - after @ after)
        dof = m - kq
        f0, f1 = residual_correlation_factor(rho), residual_correlation_factor(after)
        if dof < 1 or q < 1:
            stat, p = math.nan, math.nan
        else:
            g = f1**2 if noise.inflates(f1) else 1.0
            s2 = float(after @ after) / dof * g
            stat = drop / q / s2 if s2 > 0 else math.inf
            p = float(special.fdtrc(q, dof / g, stat))  # the F distribution's survival function
        step = delta[kq - q :]
        one = {k: float(v * math.exp(min(float(d), 700.0))) for (k, v), d in zip(fixed.items(), step)}
        return cls(
            fixed={k: float(v) for k, v in fixed.items()},
            statistic=float(stat),
            p_value=p,
            chi2_drop=drop,
            correlation_factor_fixed=f0,
            correlation_factor_free=f1,
            one_step=one,
            level=level,
        )

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "contradicted": self.contradicted, "test": "score (F form)"}


__all__ = [
    "CORRELATION_FACTOR_LIMIT",
    "DEFAULT_NOISE",
    "EDGE_NOISE_FLOOR",
    "FISHER_CONDITION_LIMIT",
    "GN_STEP_LIMIT",
    "LOG_STDERR_LIMIT",
    "SCORE_TEST_LEVEL",
    "SIGMA_MISMATCH_FACTOR",
    "Identifiability",
    "NoiseModel",
    "ScoreTest",
    "edge_noise_from_residuals",
    "gauss_newton_step_in_se",
    "halves_autocovariance",
    "halves_covariance",
    "nominal_edge_noise_um",
    "normalisation_map",
    "residual_correlation_factor",
]
