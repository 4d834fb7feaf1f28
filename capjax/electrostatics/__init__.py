"""Leaky-dielectric electrostatics of a capacitive membrane: Laplace layer operators, membrane
potentials and fields, charging laws (full and simplified current continuity, AC phasors) and
the Maxwell traction. Time in units of t_e = eps_e eps0 / sigma_e throughout."""

from .charging import (
    ChargeState,
    MembraneElectrics,
    charge_rate,
    charge_state_from_potential,
    charging_time,
    dvm_dt,
    evaluate_phasor,
    fields_from_charge,
    maxwell_wagner_time,
    periodic_state,
    steady_state,
    transmembrane_rate,
)
from .laplace import (
    LaplaceOperators,
    adjoint_double_layer_matrix,
    double_layer_matrix,
    hypersingular_matrix,
    laplace_operators,
    single_layer_matrix,
)
from .maxwell import cycle_averaged_maxwell_stress, cycle_averaged_maxwell_traction, maxwell_stress, maxwell_traction
from .potential import (
    MembraneFields,
    coupled_fields,
    fields_given_potential,
    membrane_fields,
    membrane_fields_from_operators,
    operators_for,
)

__all__ = [
    "ChargeState",
    "LaplaceOperators",
    "MembraneElectrics",
    "MembraneFields",
    "adjoint_double_layer_matrix",
    "charge_rate",
    "charge_state_from_potential",
    "charging_time",
    "coupled_fields",
    "cycle_averaged_maxwell_stress",
    "cycle_averaged_maxwell_traction",
    "double_layer_matrix",
    "dvm_dt",
    "evaluate_phasor",
    "fields_from_charge",
    "fields_given_potential",
    "hypersingular_matrix",
    "laplace_operators",
    "maxwell_stress",
    "maxwell_traction",
    "maxwell_wagner_time",
    "membrane_fields",
    "membrane_fields_from_operators",
    "operators_for",
    "periodic_state",
    "single_layer_matrix",
    "steady_state",
    "transmembrane_rate",
]
