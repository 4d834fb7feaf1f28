r"""Scenes: one physical set-up (rest shape, membrane law, bending, flow, electric field, run controls).

A scene is read from TOML and validated before anything compiles: every error
names the field, its unit and its valid range. Each TOML table is a spec
(`specs.ShapeSpec`, `MembraneSpec`, `FlowSpec`, `ElectricSpec`, `RunSpec`) that builds its
part of the model; `Scene` holds them as `scene.shape`, `scene.membrane`, `scene.flow`,
`scene.electric` (None without a field) and `scene.run`. Each physical quantity may be
given as a nondimensional group (`[flow] Ca_f = 0.1`) or, in a `[physical]`
table, as a string with units (`strain_rate = "10 1/s"`, see `capjax.units`),
from which the group is derived; giving both is an error. `Scene.resolved()`
is the fully resolved scene (physical inputs, scales, derived groups and every
nondimensional field) that goes into each output. `Scene.build()` returns the
`CapsuleModel` with only the physics the scene uses (no bending terms at
$\kappa_b=0$, no double layer at $\lambda=1$, no electrostatics without `[electric]`).

**Electric scenes.** An `[electric]` table adds a uniform field along the axis
(`capjax.electrostatics.applied.ElectricField`)::

    [electric]
    Ca_e = 0.3          # eps_e eps0 a E0^2 / E_s
    sigma_r = 10.0      # sigma_i / sigma_e
    eps_r = 1.0         # eps_i / eps_e                         (default 1)
    Cm = 50.0           # a C_m / (eps_e eps0)
    Gm = 0.0            # a G_m / sigma_e                       (default 0)
    omega = 0.0         # angular frequency of E0 cos(omega t)  (default 0: DC)
    omega_unit = "t_e"  # omega in 1/t_e (default), 1/t_cap, t_cap = Cm (1/2 + 1/sigma_r) t_e
                        # (paper section 2.3), or 1/(Cm t_e) ("Cm_t_e": the paper's RBC section,
                        # "t_cap = 282 t_e", in which its omega = 2.5 is written)
    charging = "full"   # "full" current continuity or "simplified" (RBC) form  (default "full")
    periodic = false    # true: AC periodic state at each shape, cycle-averaged traction
    t_H = 1.0           # (mu a / E_s) / t_e; k_f = 1/t_H       (default 1, the paper's t_H = t_e)

With `periodic = false` the membrane charge is a state variable and time is in
$t_e=\epsilon_e\epsilon_0/\sigma_e$ (`run.t_end`, `run.save_every` too); the shape moves with
$k_f=1/t_H$. With `periodic = true` time is the hydrodynamic $t_H$ ($k_f$ is
`flow.kinematic_factor`, default 1) and `t_H` only places the electric time scales
against the flow's (`capjax info` checks $t_{cap}\ll t_H$). A scene with `[electric]`
and no `[flow] kind` (nor `Ca_f`) has a quiescent far field; both may combine.
"""

from .scene import KNOWN as KNOWN
from .scene import RESUMABLE_CHANGES as RESUMABLE_CHANGES
from .scene import TABLES as TABLES
from .scene import Scene as Scene
from .specs import CHARGING as CHARGING
from .specs import ElectricSpec as ElectricSpec
from .specs import FlowSpec as FlowSpec
from .specs import MembraneSpec as MembraneSpec
from .specs import RunSpec as RunSpec
from .specs import ShapeSpec as ShapeSpec
