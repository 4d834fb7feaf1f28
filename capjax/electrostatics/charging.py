r"""Membrane charging: the current-continuity equations as ODE right-hand sides, and AC periodic states.

Time is in units of $t_e=\epsilon_e\epsilon_0/\sigma_e$, the membrane parameters are
$\hat C_m=aC_m/\epsilon_e\epsilon_0$, $\hat G_m=aG_m/\sigma_e$ (paper §2.3). The full current
continuity (paper eq. currentcont; Grosse & Schwan 1992) is

$$\sigma_rE_{n,i}+\epsilon_r\dot E_{n,i}=E_{n,e}+\dot E_{n,e}=\hat C_m\dot V_m+\hat G_mV_m .$$

**Full form: the state is charge.** Written with the charges on the two faces of the membrane
capacitor, $q_e=E_{n,e}-\hat C_mV_m$ (outer face) and $q_i=\hat C_mV_m-\epsilon_rE_{n,i}$ (inner face),
the two equalities are the conservation laws

$$\dot q_e=\hat G_mV_m-E_{n,e},\qquad \dot q=\sigma_rE_{n,i}-E_{n,e},\qquad q=q_e+q_i=E_{n,e}-\epsilon_rE_{n,i},$$

(conduction currents only; the displacement currents are the time derivatives of the $q$'s). The
state is $(q_e,q)$: both are continuous in time even when the applied field jumps, and for a given
shape they fix the fields instantaneously through the *linear* problem

$$V_i-V_e=V_m,\qquad E_{n,e}-\epsilon_rE_{n,i}=q,\qquad E_{n,e}-\hat C_mV_m=q_e,$$

(`potential.coupled_fields`, $\kappa=\epsilon_r$, $c=\hat C_m$), which is uniquely solvable: on a sphere
the $l$-mode of $V_m$ is $(\ldots)/(\hat C_m+\frac{l(l+1)\epsilon_r}{(l+1)+l\epsilon_r})$. The ODE is
therefore explicit, $\dot{\mathbf x}=f(\mathbf x,E_0(t))$, with no mass matrix and no $\dot E_0$. The
alternative state $(V_m,q)$ would need $\dot E_{n,e}$, i.e. the solve of $(\hat C_m-A)\dot V_m=\ldots$ and
$\dot E_0$; and a field switched on suddenly makes $V_m$ jump (the capacitive divider,
`theory.sphere_full_transient`) while the charges do not. (Charge advection by the membrane's
motion and dilution by its stretching are neglected, as in the paper.)

**Simplified (RBC) form.** When the fluids relax instantly ($t_e\to0$ compared with $t_{cap}$)
the normal fields are slaved to $V_m$ by $\sigma_rE_{n,i}=E_{n,e}$, and

$$\hat C_m\frac{dV_m}{dt}=E_{n,e}-\hat G_mV_m\qquad(t\text{ in }t_e).$$

*The paper's time units (eq. modccont).* The paper writes $\sigma_rE_{n,i}=E_{n,e}=dV_m/dt$ with time
in units of $t_{cap}t_e$. With the RBC section's own $\tilde t_{cap}=282\,\tilde t_e$, i.e. $t_{cap}=\hat C_m$,
this is the line above rescaled, exact apart from the dropped $\hat G_mV_m$ ($\hat G_m=6.75\cdot10^{-7}$).
It is not exact with §2.3's $t_{cap}=\hat C_m(\frac12+\sigma_r^{-1})$: the two sections define
$t_{cap}$ differently. With the RBC section's definition, its $\omega=2.5$ is $2.5/(282\,\tilde t_e)=1.06\cdot10^7$
rad/s, i.e. 1.68 MHz. The quoted "~10 MHz" holds only if $1.06\cdot10^7$ is read as a frequency in Hz.
The statement "$\omega<t_{cap}^{-1}$" fails in either unit ($\omega t_{cap}=2.5$ or 3.6). At that frequency a
sphere's $|V_m|/\frac32E_0a=1/|1+2.5(\frac12+\sigma_r^{-1})i|=0.27$ (0.37 if $\omega$ is read in units of §2.3's
$1/t_{cap}$; see `docs/method/rbc_parameters.md`). Here everything is in $t_e$;
scenes accept $\omega$ in $1/t_e$, $1/t_{cap}$ or $1/(\hat C_mt_e)$ (`capjax.scene`, `electric.omega_unit`).

**AC periodic state.** In $E_0\cos\omega t$ every field is $\mathrm{Re}(\hat F e^{i\omega t})$ and
$d/dt\to i\omega$: the full form becomes the static problem with complex conductivities,
$\frac{\sigma_r+i\omega\epsilon_r}{1+i\omega}E_{n,i}=E_{n,e}=\frac{\hat G_m+i\omega\hat C_m}{1+i\omega}V_m$, the
simplified form $\sigma_rE_{n,i}=E_{n,e}=(\hat G_m+i\omega\hat C_m)V_m$ (`periodic_state`).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import check_range
from .laplace import LaplaceOperators
from .potential import MembraneFields, coupled_fields, fields_given_potential


class MembraneElectrics(eqx.Module):
    r"""Nondimensional electrical parameters: $\sigma_r=\sigma_i/\sigma_e$, $\hat C_m=aC_m/\epsilon_e\epsilon_0$,
    $\epsilon_r=\epsilon_i/\epsilon_e$, $\hat G_m=aG_m/\sigma_e$ (all differentiable leaves)."""

    conductivity_ratio: Float[Array, ""] | float
    capacitance: Float[Array, ""] | float
    permittivity_ratio: Float[Array, ""] | float = 1.0
    conductance: Float[Array, ""] | float = 0.0

    def __check_init__(self):
        check_range("electric.sigma_r", self.conductivity_ratio, 1e-6, 1e6, lo_open=True)
        check_range("electric.eps_r", self.permittivity_ratio, 0.0, 1e6, lo_open=True)
        check_range("electric.Cm", self.capacitance, 0.0, 1e9, lo_open=True)
        check_range("electric.Gm", self.conductance, 0.0, 1e9)


def charging_time(params: MembraneElectrics):
    r"""The paper's $t_{cap}=\hat C_m(\frac12+\sigma_r^{-1})$ (in $t_e$): a unit sphere's charging time
    without conductance (Grosse & Schwan 1992)."""
    return params.capacitance * (0.5 + 1.0 / params.conductivity_ratio)


def maxwell_wagner_time(params: MembraneElectrics):
    r"""$t_{MW}=(2+\epsilon_r)/(2+\sigma_r)$ (in $t_e$), the interfacial-polarisation time."""
    return (2.0 + params.permittivity_ratio) / (2.0 + params.conductivity_ratio)


# ---------------------------------------------------------------------------
# simplified form: state V_m
# ---------------------------------------------------------------------------


def transmembrane_rate(
    ops: LaplaceOperators, vm: Float[Array, " n1"], e0, params: MembraneElectrics
) -> tuple[Float[Array, " n1"], MembraneFields]:
    r"""$dV_m/dt=(E_{n,e}-\hat G_mV_m)/\hat C_m$ (time in $t_e$) with the quasi-steady fields of $V_m$
    ($\sigma_rE_{n,i}=E_{n,e}$). Returns the rate and the fields (for the Maxwell traction)."""
    f = fields_given_potential(ops, vm, params.conductivity_ratio, e0)
    return (f.normal_field_out - params.conductance * vm) / params.capacitance, f


def dvm_dt(ops: LaplaceOperators, vm: Float[Array, " n1"], e0, params: MembraneElectrics) -> Float[Array, " n1"]:
    r"""The simplified (RBC) charging law $\hat C_m\dot V_m=E_{n,e}-\hat G_mV_m$, time in $t_e$ (see the
    module docstring for the paper's $t_{cap}$ scaling and its erratum)."""
    return transmembrane_rate(ops, vm, e0, params)[0]


# ---------------------------------------------------------------------------
# full form: state (q_e, q)
# ---------------------------------------------------------------------------


class ChargeState(eqx.Module):
    r"""Membrane charge at the nodes (units $\epsilon_e\epsilon_0E_0$): $q_e=E_{n,e}-\hat C_mV_m$ on the outer
    face and the net free charge $q=E_{n,e}-\epsilon_rE_{n,i}$."""

    outer_charge: Float[Array, " n1"]
    free_charge: Float[Array, " n1"]

    @classmethod
    def uncharged(cls, n: int) -> "ChargeState":
        """No charge anywhere: the state just after a field is switched on."""
        z = jnp.zeros(n + 1)
        return cls(outer_charge=z, free_charge=z)


def fields_from_charge(ops: LaplaceOperators, state: ChargeState, e0, params: MembraneElectrics) -> MembraneFields:
    """Instantaneous fields and $V_m$ of a charge state (the block solve of `potential.coupled_fields`)."""
    return coupled_fields(
        ops,
        params.permittivity_ratio,
        params.capacitance,
        e0,
        source=state.free_charge,
        membrane_source=state.outer_charge,
    )


def charge_rate(
    ops: LaplaceOperators, state: ChargeState, e0, params: MembraneElectrics
) -> tuple[ChargeState, MembraneFields]:
    r"""The full current continuity as $\dot q_e=\hat G_mV_m-E_{n,e}$, $\dot q=\sigma_rE_{n,i}-E_{n,e}$ (time in
    $t_e$). Returns the rate (a `ChargeState`) and the fields."""
    f = fields_from_charge(ops, state, e0, params)
    rate = ChargeState(
        outer_charge=params.conductance * f.transmembrane_potential - f.normal_field_out,
        free_charge=params.conductivity_ratio * f.normal_field_in - f.normal_field_out,
    )
    return rate, f


def charge_state_from_potential(
    ops: LaplaceOperators, vm: Float[Array, " n1"], free_charge, e0, params: MembraneElectrics
) -> ChargeState:
    r"""The charge state with transmembrane potential $V_m$ and free charge $q$ (e.g. $q=0$, $V_m=0$:
    an uncharged membrane in a field that has been on while the fluids did not relax)."""
    q = jnp.broadcast_to(jnp.asarray(free_charge, dtype=jnp.result_type(vm, float)), vm.shape)
    f = fields_given_potential(ops, vm, params.permittivity_ratio, e0, source=q)
    return ChargeState(outer_charge=f.normal_field_out - params.capacitance * vm, free_charge=q)


# ---------------------------------------------------------------------------
# AC periodic state (phasors) and DC steady state
# ---------------------------------------------------------------------------


def periodic_state(
    ops: LaplaceOperators, omega, params: MembraneElectrics, e0=1.0, relaxation: bool = True
) -> MembraneFields:
    r"""Complex amplitudes of the time-periodic state in the field $E_0\cos\omega t$ ($\omega$ in $1/t_e$).

    `relaxation=True`: full current continuity, $\kappa=\frac{\sigma_r+i\omega\epsilon_r}{1+i\omega}$,
    $c=\frac{\hat G_m+i\omega\hat C_m}{1+i\omega}$; `False`: the simplified RBC form, $\kappa=\sigma_r$,
    $c=\hat G_m+i\omega\hat C_m$. $\omega=0$ is the DC steady state (the uniform mode of $V_m$, free
    when $\hat G_m=0$, is fixed at its conserved value 0; see `potential.coupled_fields`, `gauge`)."""
    iw = 1j * omega
    y = params.conductance + iw * params.capacitance
    if relaxation:
        ratio = (params.conductivity_ratio + iw * params.permittivity_ratio) / (1.0 + iw)
        c = y / (1.0 + iw)
    else:
        ratio = params.conductivity_ratio + 0j
        c = y
    return coupled_fields(ops, ratio, c, e0 + 0j, gauge=True)


def steady_state(ops: LaplaceOperators, params: MembraneElectrics, e0=1.0) -> MembraneFields:
    """The DC steady state (both forms agree): $\\sigma_rE_{n,i}=E_{n,e}=\\hat G_mV_m$."""
    return coupled_fields(ops, params.conductivity_ratio, params.conductance, e0, gauge=True)


def evaluate_phasor(fields: MembraneFields, omega, t) -> MembraneFields:
    r"""The real fields $\mathrm{Re}(\hat Fe^{i\omega t})$ of a periodic state at time $t$."""
    phase = jnp.exp(1j * omega * t)
    return jax.tree_util.tree_map(lambda a: jnp.real(a * phase), fields)


# ---------------------------------------------------------------------------
# the charging laws as objects (what `applied.ElectricField` integrates)
# ---------------------------------------------------------------------------


class AbstractCharging(eqx.Module):
    r"""A charging law: the membrane charge state it integrates in time, its rate, and its
    periodic state in $E_0\cos\omega t$. A new law is a new final subclass."""

    @abc.abstractmethod
    def initial_charge(self, n: int) -> ChargeState | Float[Array, " n1"]:
        """The charge state of an uncharged membrane on `n + 1` nodes (the field just switched on)."""

    @abc.abstractmethod
    def rate(
        self, ops: LaplaceOperators, charge, e0, params: MembraneElectrics
    ) -> tuple[ChargeState | Float[Array, " n1"], MembraneFields]:
        """The charge state's rate (time in $t_e$) and the instantaneous fields in the field $E_0$ `e0`."""

    @abc.abstractmethod
    def periodic_state(self, ops: LaplaceOperators, omega, params: MembraneElectrics) -> MembraneFields:
        """The complex amplitudes of the periodic state at angular frequency `omega` (in $1/t_e$)."""


class FullCharging(AbstractCharging):
    r"""The full current continuity with charge relaxation in both fluids; state `ChargeState`
    $(q_e,q)$ (`charge_rate`; periodic state with $\kappa=\frac{\sigma_r+i\omega\epsilon_r}{1+i\omega}$)."""

    def initial_charge(self, n: int) -> ChargeState:
        return ChargeState.uncharged(n)

    def rate(self, ops, charge, e0, params):
        return charge_rate(ops, charge, e0, params)

    def periodic_state(self, ops, omega, params):
        return periodic_state(ops, omega, params, relaxation=True)


class SimplifiedCharging(AbstractCharging):
    r"""The simplified (RBC) law $\hat C_m\dot V_m=E_{n,e}-\hat G_mV_m$, the fluids relaxing at once;
    state $V_m$ (`transmembrane_rate`; periodic state with $\kappa=\sigma_r$)."""

    def initial_charge(self, n: int) -> Float[Array, " n1"]:
        return jnp.zeros(n + 1)

    def rate(self, ops, charge, e0, params):
        return transmembrane_rate(ops, charge, e0, params)

    def periodic_state(self, ops, omega, params):
        return periodic_state(ops, omega, params, relaxation=False)


__all__ = [
    "AbstractCharging",
    "ChargeState",
    "FullCharging",
    "MembraneElectrics",
    "SimplifiedCharging",
    "charge_rate",
    "charge_state_from_potential",
    "charging_time",
    "dvm_dt",
    "evaluate_phasor",
    "fields_from_charge",
    "maxwell_wagner_time",
    "periodic_state",
    "steady_state",
    "transmembrane_rate",
]
