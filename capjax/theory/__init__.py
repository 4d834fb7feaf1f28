"""Closed-form small-deformation predictions for validating capjax.

Pure ``numpy``/``math``: this package imports nothing from JAX (or from the
rest of capjax) so that it can be used standalone as an oracle in tests.
The derivations are in ``docs/method/small_deformation.md`` (written there in
``(x, sigma) = (y, r)``).

## Conventions (used throughout, as in the rest of capjax)

* Axisymmetric coordinates ``(r, y)``: ``y`` along the symmetry axis, ``r``
  the distance from it; ``R = sqrt(r^2 + y^2)`` the distance from the centre.
  The polar angle ``theta`` is measured from the **+y** axis, so a point of the
  sphere ``R = a`` is ``(r, y) = a (sin theta, cos theta)``, the outward normal
  is ``n = (sin theta, cos theta)`` and the meridional tangent is
  ``e_theta = (cos theta, -sin theta)`` (north to south).
* Uniaxial extensional flow ``u_inf = E . x`` along ``y``, i.e.
  ``u_r = -e r``, ``u_y = 2 e y`` (Cartesian ``E = e diag(-1, 2, -1)`` with ``y``
  second); the undisturbed pressure is 0.
* Taylor deformation ``D = (L - B)/(L + B)`` (``L`` axial length, ``B``
  equatorial diameter).
* Capsule: sphere of radius ``a``; outer viscosity ``mu``; inner ``lambda mu``;
  linearised 2D membrane with shear modulus ``G_s``, 2D Poisson ratio
  ``nu_s``, area modulus ``K_s = G_s (1 + nu_s)/(1 - nu_s)`` and surface Young
  modulus ``E_s = 2 G_s (1 + nu_s)``; no bending stiffness, no prestress.
  Capillary number ``Ca_f = mu e a / E_s``.
* Drop: constant tension ``gamma``, ``Ca = mu e a / gamma``.
* Small-deformation shapes are written ``R(theta) = a (1 + f P2(cos theta))``.
* Electric field ``E0 e_y`` (along the axis); nondimensional as in
  ``capjax.electrostatics`` (time in units of ``t_e = eps_e eps0/sigma_e``).

All functions broadcast over numpy arrays and return floats/arrays.

## Modules

* ``membrane``: linearised membrane constants (neo-Hookean, Skalak; Barthès-Biesel et al. 2002).
* ``shape``: the P2 mode and its Taylor deformation.
* ``capsule``: first-order capsule in flow (Barthès-Biesel & Rallison 1981) and in a DC field.
* ``drop``: first-order drop (Taylor 1932, 1934).
* ``rigid_sphere``: Stokes flow past a fixed sphere in a straining flow (Lamb).
* ``electric``: membrane potential and fields of a spherical cell (Schwan 1957; Kotnik et al. 1997).
"""

from .capsule import CapsuleFirstOrder as CapsuleFirstOrder
from .capsule import capsule_dc_steady_deformation_slope as capsule_dc_steady_deformation_slope
from .capsule import capsule_deformation_extensional as capsule_deformation_extensional
from .capsule import capsule_deformation_shear as capsule_deformation_shear
from .capsule import capsule_displacement_extensional as capsule_displacement_extensional
from .capsule import capsule_first_order_extensional as capsule_first_order_extensional
from .capsule import capsule_linear_flow_coefficient as capsule_linear_flow_coefficient
from .capsule import capsule_material_positions_extensional as capsule_material_positions_extensional
from .capsule import capsule_p2_amplitude_extensional as capsule_p2_amplitude_extensional
from .capsule import capsule_shape_extensional as capsule_shape_extensional
from .capsule import capsule_strains_extensional as capsule_strains_extensional
from .capsule import capsule_tensions_extensional as capsule_tensions_extensional
from .drop import drop_deformation_extensional as drop_deformation_extensional
from .drop import drop_deformation_shear as drop_deformation_shear
from .drop import drop_linear_flow_coefficient as drop_linear_flow_coefficient
from .drop import drop_p2_amplitude_extensional as drop_p2_amplitude_extensional
from .drop import drop_relaxation_rate as drop_relaxation_rate
from .drop import drop_steady_interface_velocity_extensional as drop_steady_interface_velocity_extensional
from .drop import spherical_drop_velocity_extensional as spherical_drop_velocity_extensional
from .electric import SphereMembraneFields as SphereMembraneFields
from .electric import schwan_ac_amplitude as schwan_ac_amplitude
from .electric import schwan_charging_time as schwan_charging_time
from .electric import schwan_steady_amplitude as schwan_steady_amplitude
from .electric import schwan_transient_amplitude as schwan_transient_amplitude
from .electric import sphere_charge_readout as sphere_charge_readout
from .electric import sphere_charging_system as sphere_charging_system
from .electric import sphere_field_coefficients as sphere_field_coefficients
from .electric import sphere_full_transient as sphere_full_transient
from .electric import sphere_maxwell_stress as sphere_maxwell_stress
from .electric import sphere_membrane_fields as sphere_membrane_fields
from .electric import sphere_potential as sphere_potential
from .membrane import NEO_HOOKEAN_POISSON as NEO_HOOKEAN_POISSON
from .membrane import NEO_HOOKEAN_YOUNG_OVER_SHEAR as NEO_HOOKEAN_YOUNG_OVER_SHEAR
from .membrane import area_over_shear as area_over_shear
from .membrane import skalak_area_over_shear as skalak_area_over_shear
from .membrane import skalak_poisson as skalak_poisson
from .membrane import skalak_young_over_shear as skalak_young_over_shear
from .membrane import young_over_shear as young_over_shear
from .rigid_sphere import RigidSphereTraction as RigidSphereTraction
from .rigid_sphere import rigid_sphere_flow as rigid_sphere_flow
from .rigid_sphere import rigid_sphere_flow_extensional as rigid_sphere_flow_extensional
from .rigid_sphere import rigid_sphere_stresslet_coefficient as rigid_sphere_stresslet_coefficient
from .rigid_sphere import rigid_sphere_surface_pressure_extensional as rigid_sphere_surface_pressure_extensional
from .rigid_sphere import rigid_sphere_traction_extensional as rigid_sphere_traction_extensional
from .shape import legendre_p2 as legendre_p2
from .shape import p2_from_taylor_deformation as p2_from_taylor_deformation
from .shape import taylor_deformation_from_p2 as taylor_deformation_from_p2
