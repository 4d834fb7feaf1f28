"""inverse.continuation: damped Newton, pseudo-arclength through a fold, stability by symmetry
class, the branch against independent trajectories, and `steady_sweep` (capjax sweep --steady).

One problem for every capsule test (a sphere, N = 12, Skalak C = 1, extensional flow, the
net-flux correction on so that the trajectory's volume is exactly the bordered problem's), so
that one compiled continuation step serves them all (`SteadyFamily` normalises the trajectory
controls and traces the range)."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax
import inverse
from capjax.integrate import SolveOptions
from capjax.scene import Scene
from inverse import continuation as C
from inverse.steady import central_jacobian

N = 12
SCENE = Scene.from_dict(
    {
        "scene": {"name": "sphere_branch"},
        "shape": {"kind": "sphere", "n": N},
        "membrane": {"C": 1.0},
        "flow": {"kind": "extensional", "Ca_f": 0.02},
        "run": {"conserve_volume": True},
    }
)


@pytest.fixture(scope="module")
def problem():
    return C.problem_from_scene(SCENE)


@pytest.fixture(scope="module")
def branch(problem):
    pr, theta = problem
    return C.steady_branch(pr, "Ca_f", 0.0, 0.04, theta=theta, max_points=30)


# -- the continuation machinery on an analytic fold ------------------------------------------------


class Parabola(C.AbstractFamily):
    """x^2 + p - 1 = 0: a fold at p = 1, x = 0 (one unknown, no symmetry)."""

    scale: jax.Array

    def residual(self, u):
        return jnp.atleast_1d(u[0] ** 2 + self.scale * u[1] - 1.0)

    def jacobian(self, u):
        return central_jacobian(self.residual, u, 1e-6)

    def observe(self, u):
        zero = jnp.zeros(())
        return C.Observed(r=u[:1], y=jnp.zeros(1), grad_volume=jnp.ones(1), deformation=u[0], rate=zero, dimple=zero)


def _no_symmetry():
    return np.eye(1), np.zeros((1, 0))


def test_pseudo_arclength_passes_and_locates_an_analytic_fold():
    """The capsule branch of this scene has no fold up to Ca_f = 0.05 (D grows monotonically), so the
    arclength machinery is checked on x^2 + p = 1 from (x, p) = (-1, 0): it must pass the fold at
    p = 1 (dp/ds changes sign, x changes sign) and locate it to 1e-3 relative (the locate tolerance,
    1e-6, with margin); natural-parameter continuation must stop at the fold instead."""
    fam = Parabola(scale=jnp.asarray(2.0))
    u0 = jnp.asarray([-1.0, 0.0])
    br = C.continue_branch(fam, u0, 2.0, bases=_no_symmetry(), max_points=40, locate_rtol=1e-6, end_at_fold=True)
    assert br.status == "fold" and len(br.folds) == 1, (br.status, br.folds)
    fold = br.folds[0]
    assert fold.located and abs(fold.parameter - 1.0) < 1e-3, fold
    assert abs(fold.deformation) < 0.05  # x at the fold: 0 (|x| ~ sqrt(1 - p))
    assert br.deformation[-1] > 0 > br.deformation[0]  # the branch came back on the other side
    # every point is on the curve: residual at round-off of the Newton tolerance
    np.testing.assert_allclose(br.deformation**2 + br.parameter, 1.0, atol=1e-9)
    nat = C.continue_branch(fam, u0, 2.0, bases=_no_symmetry(), method=C.NaturalParameter(), max_points=60)
    assert not nat.ok and "ds_min" in nat.status and nat.parameter.max() < 1.0


def test_damped_newton_reports_a_failure_instead_of_diverging():
    """A residual without a root (x^2 + 1): the line search finds no descent, the solve says so."""
    fun = lambda x: x**2 + 1.0  # noqa: E731
    res = C.damped_newton(fun, lambda x: central_jacobian(fun, x, 1e-6), jnp.asarray([0.3]))
    assert not bool(res.converged) and bool(jnp.all(jnp.isfinite(res.x))) and float(jnp.abs(res.x[0])) < 10


# -- the capsule -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def warm(problem):
    pr, _ = problem
    st, res = C.steady_newton(pr, (0.005, 1.0), None)
    assert bool(st.ok), res
    return st


def test_damped_newton_converges_from_a_far_warm_start_to_the_branch(problem, warm):
    """From the steady state at Ca_f = 0.005 straight to Ca_f = 0.04 (D from 0.08 to 0.32): the
    damped Newton converges, to the point a continuation branch reaches in natural steps from 0.005
    (the same equations, another path: agreement to the Newton tolerance, 1e-7 in the unknowns)."""
    pr, _ = problem
    damped, res = C.steady_newton(pr, (0.04, 1.0), warm, C.NewtonOptions(max_steps=40))
    assert bool(damped.ok), res
    assert int(res.iterations) > 3  # not a trivial step: the trust bound and the line search acted
    br = C.steady_branch(pr, "Ca_f", 0.005, 0.04, theta=(0.005, 1.0), method=C.NaturalParameter(), warm=warm)
    assert br.ok and br.parameter[-1] == pytest.approx(0.04, rel=1e-12)
    np.testing.assert_allclose(damped.r, br.r[-1], atol=1e-7)
    np.testing.assert_allclose(damped.y, br.y[-1], atol=1e-7)


@pytest.mark.slow  # compiles the fit's undamped Newton (implicit_steady): minutes on a loaded 2-core box
def test_the_undamped_newton_diverges_on_that_step(problem, warm):
    """The same step by the undamped Newton of `implicit_steady` (warm start, no trajectory
    fallback): it diverges (an update of O(1) and more), as issue 14 reports for the fit's Newton;
    measured: last update 16, max |dx/dt| 1e4 from Ca_f = 0.005 to 0.06."""
    pr, _ = problem
    theta = jnp.asarray([0.04, 1.0])
    undamped = inverse.steady.implicit_steady(
        pr, theta, inverse.WarmStart(warm.state, jnp.asarray(True)), fallback=False
    )
    assert not bool(undamped.ok) and float(undamped.newton_update) > 1e-2, undamped.newton_update


def test_sphere_at_rest_is_stable_in_both_classes_and_the_split_is_a_block_split(problem, branch):
    """At Ca_f = 0 the sphere is the stress-free rest shape: every mode decays. The reflection is an
    orthogonal involution that commutes with the Jacobian, and the Jacobian in its eigenbases is
    block diagonal: the off-diagonal blocks are at the level of the central-difference Jacobian's
    error (h = 1e-6: truncation ~1e-12, round-off eps/h ~ 1e-10 relative; held to 1e-8)."""
    pr, theta = problem
    assert branch.parameter[0] == 0.0 and abs(branch.deformation[0]) < 1e-12
    assert branch.symmetric[0].real < 0 and branch.antisymmetric[0].real < 0
    fam = C.SteadyFamily.create(pr, "Ca_f", jnp.asarray(theta).at[0].set(0.0), pr.base_model.initial_state(), 0.04)
    r = C.reflection(fam)
    np.testing.assert_allclose(r @ r, np.eye(r.shape[0]), atol=1e-13)
    np.testing.assert_allclose(r, r.T, atol=1e-13)
    sym, anti = C.symmetry_bases(r)
    assert sym.shape[1] + anti.shape[1] == r.shape[0] and sym.shape[1] > 0 and anti.shape[1] > 0
    for k in (0, len(branch) // 2, len(branch) - 1):  # at rest and along the branch (a deformed state)
        u = fam.point(capjax.State(branch.r[k], branch.y[k]), branch.parameter[k])
        jc = np.asarray(eqx.filter_jit(lambda f, u: f.jacobian(u))(fam, u)[0])[:, :-1]
        scale = np.linalg.norm(jc)
        assert np.linalg.norm(r @ jc @ r - jc) < 1e-8 * scale
        gv = np.asarray(jax.grad(fam.volume_error)(u[:-1]))
        ss, aa, sa, as_ = C.class_blocks(jc, sym, anti, gv)
        assert np.linalg.norm(sa) < 1e-8 * scale and np.linalg.norm(as_) < 1e-8 * scale
        # the classes hold every eigenvalue of the unbordered Jacobian but the volume mode's
        # (0: nabla V^T J = 0; the border adds w nabla V^T, which vanishes on the complement). In the
        # unknowns nabla V^T J = 0 holds up to the frozen filter modes (damped below freeze = 1e-3):
        # measured 1e-4 relative at Ca_f = 0.02, held to freeze
        ev = np.linalg.eigvals(jc - np.outer(np.asarray(fam.border), gv))
        parts = np.concatenate([np.linalg.eigvals(ss), np.linalg.eigvals(aa)])
        ev = np.delete(ev, np.argmin(np.abs(ev)))
        np.testing.assert_allclose(np.sort(ev.real), np.sort(parts.real), atol=pr.freeze * np.abs(ev).max())
    assert np.all(branch.coupling < 1e-8)
    assert np.all(np.real(branch.symmetric) < 0) and np.all(np.real(branch.antisymmetric) < 0)
    assert not branch.folds and not branch.bifurcations and branch.ok


@pytest.mark.slow  # compiles and runs two trajectories to max |dx/dt| < 1e-7 (minutes on a loaded box)
def test_branch_points_are_the_trajectories_steady_states(problem, branch):
    """Two branch points against `capjax.simulate` from the rest shape to the steady event
    (max |dx/dt| < 1e-7). A trajectory stopped at rate rho is within rho / |lambda| of the steady
    state, lambda the slowest decay rate of the Jacobian (the smallest |Re| but the volume mode's):
    the meridians must agree to 10 rho / |lambda| (and the branch's max |dx/dt|, set by the Newton
    tolerance, measured 3e-9, is below rho)."""
    pr, theta = problem
    tol = 1e-7
    options = SolveOptions(rtol=1e-8, atol=1e-10, steady_tol=tol, max_steps=20000)
    for k in (len(branch) // 4, len(branch) // 2):  # Ca_f of about 0.01 and 0.02
        ca = float(branch.parameter[k])
        traj = capjax.simulate(pr.model(jnp.asarray([ca, theta[1]])), 4000.0, None, options=options)
        assert bool(traj.event_mask[0]), f"no steady event at Ca_f = {ca}"
        fam = C.SteadyFamily.create(pr, "Ca_f", jnp.asarray([ca, theta[1]]), pr.base_model.initial_state(), 1.0)
        u = fam.point(capjax.State(branch.r[k], branch.y[k]), ca)
        jc = np.asarray(eqx.filter_jit(lambda f, u: f.jacobian(u))(fam, u)[0])[:, :-1]
        ev = np.linalg.eigvals(jc)
        ev = np.delete(ev, np.argmin(np.abs(ev)))
        slowest = np.min(np.abs(ev.real))
        bound = 10 * tol / slowest
        assert np.max(np.abs(traj.state_final.r - branch.r[k])) < bound, (ca, bound)
        assert np.max(np.abs(traj.state_final.y - branch.y[k])) < bound, (ca, bound)
        d = float(capjax.deformation(traj.state_final.r, traj.state_final.y))
        assert abs(d - branch.deformation[k]) < bound
        assert branch.rate[k] < tol  # the branch point is steadier than the trajectory's stop


def test_steady_sweep_writes_its_file_and_refuses_to_overwrite(problem, tmp_path, capsys):
    import xarray as xr

    values = np.linspace(0.01, 0.02, 3)
    # the names as `capjax sweep --steady` passes them: table.key
    assert C.steady_sweep(SCENE, {"flow.Ca_f": values}, tmp_path, overwrite=False, progress=True) == 0
    path = tmp_path / "sphere_branch_branch.nc"
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert ds.sizes["point"] >= 2 and "Ca_f" in ds.coords
        assert ds["Ca_f"].values[0] == pytest.approx(0.01) and ds["Ca_f"].values[-1] >= 0.02 - 1e-12
        assert np.all(np.diff(ds["Ca_f"].values) <= 0.005 + 1e-12)  # steps at most the values' spacing
        assert np.all(ds["leading_symmetric"].values < 0) and ds.attrs["status"] == "ok"
    out = capsys.readouterr().out
    assert "D = " in out and "symmetric: stable" in out and "no folds or bifurcations" in out
    before = path.stat().st_mtime_ns
    assert C.steady_sweep(SCENE, {"Ca_f": values}, tmp_path, overwrite=False, progress=False) == 2
    assert "exists" in capsys.readouterr().err and path.stat().st_mtime_ns == before


@pytest.mark.parametrize(
    "vary, message",
    [
        ({"Ca_f": [0.01, 0.02], "C": [1.0, 2.0]}, "exactly one parameter"),
        ({"kappa_b": [0.0, 1.0]}, "not a continuable parameter"),
        ({"electric.Ca_e": [0.1, 0.2]}, "not a continuable parameter"),
        ({"membrane.Ca_f": [0.01, 0.02]}, "not a continuable parameter"),
        ({"Ca_f": [0.02, -0.01]}, "must be >= 0"),
        ({"Ca_f": [0.01]}, "at least two finite values"),
        ({"Ca_f": [0.01, math.nan]}, "at least two finite values"),
    ],
)
def test_steady_sweep_refuses_bad_input_before_compiling(tmp_path, capsys, vary, message):
    assert C.steady_sweep(SCENE, vary, tmp_path, overwrite=False, progress=False) == 2
    err = capsys.readouterr().err
    assert err.startswith("capjax: error: ") and message in err
    assert not any(tmp_path.iterdir())


def test_a_scene_that_cannot_be_continued_is_refused(tmp_path, capsys):
    scene = SCENE.replace(membrane={"law": "neo_hookean"})
    assert C.steady_sweep(scene, {"Ca_f": [0.01, 0.02]}, tmp_path, overwrite=False, progress=False) == 2
    assert "Skalak" in capsys.readouterr().err
