"""Scenarios as data: the paper's Sets 1-4 (§4) as TOML files, validated on load.

A scenario is a frozen :class:`Scenario`. It is read from a TOML file
(:func:`load_scenario`), changed with dotted ``KEY=VALUE`` overrides
(:func:`load_scenario` ``overrides=`` or :meth:`Scenario.with_overrides`, the CLI's
``--set``) and turned into a plant, a controller and an initial state by :func:`build_run`.

The package: :mod:`~exo_pin.scenarios.scenario` (the dataclasses),
:mod:`~exo_pin.scenarios.schema` (the keys a file may hold), :mod:`~exo_pin.scenarios.loading`
(reading, validating, overrides, finding the packaged files) and
:mod:`~exo_pin.scenarios.build` (the human motion and the run of one controller).

File layout (``scenarios/set2_lsp.toml``; units are in the key names)::

    description = "Set 2, left support: ..."   # one line, shown by `exo-pin list`
    paper_set = 2                  # optional: which of the paper's Sets (1-4) it is
    phase = "LSP"                  # "LSP" or "DSP" (the phases with the paper's trajectories)
    task = "interaction"           # "tracking" (Set 1) or "interaction" (Sets 2-4)
    controllers = ["FARC+C1", "FARC+C2"]   # tracking: C1, C2; interaction: FARC+C1, FARC+C2
    duration_s = 8.0               # simulated time [s] > 0
    steady_from_s = 4.0            # optional: start of the metrics' steady window [s], in
                                   # [0, duration_s); default: the second half of the run
    dt_s = 1e-4                    # optional, plant step and controller period [s] > 0
    log_every = 10                 # optional, keep one sample in N (10: a 1 kHz log) >= 1

    [human]                        # optional
    reference = "paper"            # the paper's joint sinusoids for the phase (§4.2)
    right_sole_x_m = 0.10          # DSP only: the right sole's fixed x [m] (left sole at 0)

    [interface]                    # interaction only: the PLANT's interface (Eq. 28)
    stiffness_translational_N_per_m = 1e4     # > 0 (default 1e4, DESIGN.md section 6)
    stiffness_rotational_Nm_per_rad = 500.0   # > 0 (default 500)
    damping_translational_Ns_per_m = 0.0      # >= 0 (Set 4: B_hm)
    damping_rotational_Nms_per_rad = 0.0      # >= 0

    [model]                        # optional: your own exoskeleton (CLI: --urdf FILE)
    urdf = "my_exo.urdf"           # relative to this file; its *_pivot_parent / *_pivot_child
                                   # frames give the cylinders' geometry
    hydraulics = "my_hydraulics.toml"   # the hydraulic values (default models/hydraulics.toml)

    [payload]                      # optional: a point mass on a link of the PLANT (Set 3)
    body = "r_shank"               # a link of the URDF
    mass_kg = 2.72                 # > 0
    com_m = [0.0, -0.2, 0.0]       # its position in the link frame [m]

    [gains]                        # optional: controller gains for this phase (tuning sweeps),
    c1_kp = 40.0                   # each replacing the preset for every joint / component:
    farc_K1 = 140.0                # c1_kp, c1_ki, c1_kd, c1_vf, c1_flow_feedforward,
                                   # c1_velocity_filter_hz, farc_K1, farc_gamma,
                                   # farc_differentiator_bandwidth_rad_s (GainsSpec)

Modelling errors are plant-only, as in the paper: the controller always keeps the nominal
rigid-body model (no payload) and the nominal interface (the file's stiffness, no damping).

Every rule is checked on load; a violation raises :class:`ScenarioError` with one line
``<file>: <key>: expected <what>, got <value>`` (for an override, ``<file> (--set
<KEY=VALUE>): ...``). A key that has no effect in the scenario (``interface`` in a tracking
scenario, ``human.right_sole_x_m`` in LSP) is an error too, so that an override never
silently does nothing.
"""

from __future__ import annotations

from ..exceptions import ScenarioError as ScenarioError
from . import build, loading, scenario, schema
from .build import *  # noqa: F403  (each submodule's public names are this package's)
from .loading import *  # noqa: F403
from .scenario import *  # noqa: F403
from .schema import *  # noqa: F403

__all__ = sorted(["ScenarioError", *build.__all__, *loading.__all__, *scenario.__all__, *schema.__all__])
