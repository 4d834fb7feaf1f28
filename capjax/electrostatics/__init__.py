"""Leaky-dielectric electrostatics of a capacitive membrane: Laplace layer operators, membrane
potentials and fields, charging laws (full and simplified current continuity, AC phasors),
the Maxwell traction and the applied field that couples them to the capsule. Time in units of
t_e = eps_e eps0 / sigma_e throughout."""

from .applied import ElectricField as ElectricField
from .charging import AbstractCharging as AbstractCharging
from .charging import ChargeState as ChargeState
from .charging import FullCharging as FullCharging
from .charging import MembraneElectrics as MembraneElectrics
from .charging import SimplifiedCharging as SimplifiedCharging
from .charging import charge_rate as charge_rate
from .charging import charge_state_from_potential as charge_state_from_potential
from .charging import charging_time as charging_time
from .charging import dvm_dt as dvm_dt
from .charging import evaluate_phasor as evaluate_phasor
from .charging import fields_from_charge as fields_from_charge
from .charging import maxwell_wagner_time as maxwell_wagner_time
from .charging import periodic_state as periodic_state
from .charging import steady_state as steady_state
from .charging import transmembrane_rate as transmembrane_rate
from .laplace import LaplaceOperators as LaplaceOperators
from .laplace import adjoint_double_layer_matrix as adjoint_double_layer_matrix
from .laplace import double_layer_matrix as double_layer_matrix
from .laplace import hypersingular_matrix as hypersingular_matrix
from .laplace import laplace_operators as laplace_operators
from .laplace import single_layer_matrix as single_layer_matrix
from .maxwell import cycle_averaged_maxwell_stress as cycle_averaged_maxwell_stress
from .maxwell import cycle_averaged_maxwell_traction as cycle_averaged_maxwell_traction
from .maxwell import maxwell_stress as maxwell_stress
from .maxwell import maxwell_traction as maxwell_traction
from .potential import MembraneFields as MembraneFields
from .potential import coupled_fields as coupled_fields
from .potential import fields_given_potential as fields_given_potential
from .potential import membrane_fields as membrane_fields
from .potential import membrane_fields_from_operators as membrane_fields_from_operators
from .potential import operators_for as operators_for
