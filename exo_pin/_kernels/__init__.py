"""Compiled numeric kernels for the hot path (numba, cached on disk after the first call).

Every kernel has a plain reference elsewhere (numpy, Pinocchio, or the ``backend="reference"`` path of
the class it speeds up) and a test that holds the two together. :data:`KERNELS` is that map:
one :class:`KernelEntry` per kernel that another module calls (every public compiled function
of this package, and the privately named ones other modules import), with its reference and
its test; ``tests/test_kernels.py`` checks that the map is complete and that every reference
and test in it exists.

Modules, by concept:

=================== ===================================================================
``hydraulics``      the cylinder formulas, each once (Eq. 27, 30, 34-35); reads the packed
                    parameters (:attr:`exo_pin.hydraulics.HydraulicParameters.packed`)
``interface``       the interaction frames' kinematics and the spring wrench (Eq. 28)
``linalg``          the KKT solve of a phase's forward dynamics, one Gaussian elimination,
                    numpy's LAPACK solve (C2's observer) without numba's generic checks
``planar``          the planar rigid-body kernel (kinematics, M, C, G, frame Jacobians)
``plant``           the plant's stage, RK4 step and simulator step on the planar kernel
``plant_backend``   the plant's compiled backend: the Python side that drives those kernels
``pinocchio_stage`` the plant's stage on Pinocchio's arrays (robots the planar kernel refuses)
``human``           the human's motion sampled on its time grid
``reduction``       a phase's reduced model
``allocation``      C2's torque allocation (Eq. 40)
``polish``          the QP polish (ProxQP's active set solved exactly, deterministically)
``arc``             C2's per-sample arithmetic and its fused tick (Eqs. 39-45)
``intent``          FARC's update and its inverse kinematics (Eqs. 36-37)
``filters``         the differentiators' steps (FARC's state-variable filter, C1's difference)
``loop``            the compiled closed loop: the built-in cascades' tick and many plant steps
``cache``           where numba caches them (the install, the user's cache folder, a temporary one)
``jit``             how they compile: ``entry`` (Python calls it) or ``kernel`` (only kernels do:
                    no CPython wrapper; a Python call goes to a twin)
``precompile``      a first run's compile on two cores (a helper process compiles one share
                    of the compiled loop's kernels into the cache; ``_loop_signatures``)
=================== ===================================================================
"""

from __future__ import annotations

from typing import NamedTuple

from .cache import configure_cache

__all__ = ["KERNELS", "KernelEntry"]

configure_cache()  # before the first kernel module: a read-only install caches elsewhere


class KernelEntry(NamedTuple):
    """One compiled kernel, its reference and the test that holds them together.

    Attributes:
        kernel: ``module.function`` within ``exo_pin._kernels`` (``"hydraulics.valve_flows"``).
        reference: the dotted path of the reference it must match (a function, a class whose
            ``backend="reference"`` path is the reference, or a Pinocchio function).
        test: ``tests/<file>.py::<test function>``.
    """

    kernel: str
    reference: str
    test: str


def _tested_by(test: str, references: dict[str, str]) -> tuple[KernelEntry, ...]:
    """The entries of the kernels -> references that ``test`` holds together."""
    return tuple(KernelEntry(kernel, reference, test) for kernel, reference in references.items())


_FAST = "tests/test_fast_paths.py::"
_BLOCKS = "tests/test_control_blocks.py::"
_PLANT = "exo_pin.plant.Plant"  # Plant(backend="reference"): the plain composition of the public functions

#: Every kernel that another module calls -> its reference and test (see the module docstring).
KERNELS: tuple[KernelEntry, ...] = (
    # the cylinders: numpy references in exo_pin.hydraulics (cylinder.py)
    *_tested_by(
        "tests/test_hydraulics.py::test_kernel_formula_matches_the_numpy_reference",
        {
            "hydraulics.length_and_arm": "exo_pin.hydraulics.length_and_moment_arm",
            "hydraulics.chamber_volumes": "exo_pin.hydraulics.chamber_volumes",
            "hydraulics.moment_arms": "exo_pin.hydraulics.length_and_moment_arm",
            "hydraulics.load_force": "exo_pin.hydraulics.load_force",
            "hydraulics.joint_damping": "exo_pin.hydraulics.joint_damping",
            "hydraulics.reduced_friction": "exo_pin.hydraulics.reduced_friction_matrix",
            "hydraulics.saturate": "exo_pin.hydraulics.valve_flows",
            "hydraulics.pressure_drops": "exo_pin.hydraulics.pressure_drops",
            "hydraulics.signed_sqrt": "exo_pin.hydraulics.valve_flows",
            "hydraulics.valve_flows": "exo_pin.hydraulics.valve_flows",
            "hydraulics.lumped_flow_gain": "exo_pin.hydraulics.lumped_terms",
            "hydraulics.lumped_displacement": "exo_pin.hydraulics.lumped_terms",
            "hydraulics.lumped_null_leakage": "exo_pin.hydraulics.lumped_terms",
            "hydraulics.pressure_rates": "exo_pin.hydraulics.pressure_derivatives",
            "hydraulics.hydraulic_rhs": "exo_pin.hydraulics.pressure_derivatives",
            "hydraulics.net_inflows": "exo_pin.hydraulics.chamber_derivatives",
            "hydraulics.chamber_rate": "exo_pin.hydraulics.chamber_derivatives",
            "hydraulics.cavitating_rhs": "exo_pin.hydraulics.chamber_derivatives",
            "hydraulics.split_chamber": "exo_pin.hydraulics.cavitation_split",
            "hydraulics.cavitation_step": "exo_pin.hydraulics.cavitation_split",
            "hydraulics.cavitation_on": "exo_pin.hydraulics.HydraulicParameters",
            "hydraulics.valve_rhs": "exo_pin.hydraulics.valve_derivatives",
        },
    ),
    # dense linear algebra
    *_tested_by(
        "tests/test_kernels.py::test_linear_algebra_matches_numpy",
        {
            "linalg.pivot_row": "numpy.linalg.solve",
            "linalg.cholesky_lower": "numpy.linalg.cholesky",
            "linalg.forward_columns": "scipy.linalg.solve_triangular",
            "linalg.solve_in_place": "numpy.linalg.solve",
            "linalg.kkt_solve": "exo_pin.constrained.forward_dynamics",
            "linalg.kkt_solve_ws": "exo_pin.constrained.forward_dynamics",
            "linalg.nan_max": "numpy.max",
            "linalg.row_dot": "numpy.dot",
        },
    ),
    *_tested_by(
        "tests/test_kernels.py::test_lapack_solve_is_numpys_solve_bit_for_bit",
        {"linalg.lapack_solve": "numpy.linalg.solve"},
    ),
    # the planar rigid-body kernel against Pinocchio
    *_tested_by(
        "tests/test_planar_kernel.py::test_frames_match_pinocchio",
        {
            "planar.forward": "pinocchio.forwardKinematics",
            "planar.frame_pose": "pinocchio.updateFramePlacements",
            "planar.point_jacobian": "pinocchio.getFrameJacobian",
            "planar.frame_jacobian": "pinocchio.getFrameJacobian",
            "planar.frame_jacobian_dot": "pinocchio.getFrameJacobianTimeVariation",
            "planar.frame_drift": "pinocchio.getFrameClassicalAcceleration",
        },
    ),
    *_tested_by(
        "tests/test_planar_kernel.py::test_dynamics_match_pinocchio",
        {
            "planar.mass_matrix": "pinocchio.crba",
            "planar.bias_terms": "pinocchio.nonLinearEffects",
            "planar.coriolis_matrix": "pinocchio.computeCoriolisMatrix",
        },
    ),
    # the reduced model (spatial_rows: Pinocchio's 6 x nv layout of the planar Jacobians)
    *_tested_by(
        "tests/test_constrained.py::test_fast_reduced_model_matches_reference",
        {
            "planar.spatial_rows": "pinocchio.getFrameJacobian",
            "reduction.invert_small": "numpy.linalg.inv",
            "reduction.reduce_phase": "exo_pin.constrained.reduced_model_reference",
            "reduction.reduce_phase_planar": "exo_pin.constrained.reduced_model_reference",
        },
    ),
    # the plant on the planar kernel, and its parts
    *_tested_by(
        _FAST + "test_derivative_matches_reference",
        {
            "plant.packed_views": _PLANT,
            "plant.output_views": _PLANT,
            "plant.nan_sum": _PLANT,
            "plant.state_nv": "exo_pin.plant.StateLayout",
            "plant.void_offset": "exo_pin.plant.StateLayout",
            "plant.actuation": "exo_pin.hydraulics.pressure_derivatives",
            "plant.actuated_force": _PLANT,
            "plant.interface_force": "exo_pin.interface.interaction_wrench",
            "plant.planar_supported": _PLANT,
            "plant.planar_stage": _PLANT,
        },
    ),
    *_tested_by(
        _FAST + "test_rk4_step_matches_reference",
        {
            "plant.rk4_update": "exo_pin.plant.Plant.reference_rk4_step",
            "plant.cavitation_update": "exo_pin.plant.Plant.reference_rk4_step",
            "plant.planar_rk4": "exo_pin.plant.Plant.reference_rk4_step",
            "plant.planar_rk4_sampled": "exo_pin.plant.Plant.reference_rk4_step",
        },
    ),
    *_tested_by(
        _FAST + "test_interaction_and_constraint_residual_match_reference",
        {
            "plant.planar_interaction": "exo_pin.plant.Plant.reference_interaction",
            "plant.planar_constraint_residual": "exo_pin.plant.Plant.reference_constraint_residual",
            "interface.planar_interface_kinematics": "exo_pin.interface.exo_interaction_state",
            "interface.spring_wrench": "exo_pin.interface.interaction_wrench",
        },
    ),
    *_tested_by(
        _FAST + "test_short_run_logs_match_reference", {"plant.planar_sim_step": "exo_pin.sim.simulate"}
    ),
    # the plant on Pinocchio's arrays
    *_tested_by(
        _FAST + "test_pinocchio_fed_stage_matches_reference",
        {
            "pinocchio_stage.plant_stage": _PLANT,
            "pinocchio_stage.interface_wrench": "exo_pin.plant.Plant.reference_interaction",
            "pinocchio_stage.constraint_residual": "exo_pin.plant.Plant.reference_constraint_residual",
            "interface.interface_kinematics": "exo_pin.interface.exo_interaction_state",
        },
    ),
    *_tested_by(
        _FAST + "test_exo_interaction_state_is_unchanged",
        {"interface.interaction_state": "exo_pin.interface.exo_interaction_state"},
    ),
    *_tested_by(
        _FAST + "test_human_grid_sampling_is_bitwise_human_motion_at",
        {"human.human_sample": "exo_pin.human.HumanMotion.at"},
    ),
    # C2's allocation (privately named: exo_pin.control.allocation and _kernels.arc import them)
    *_tested_by(
        _BLOCKS + "test_square_allocation_in_single_support",
        {"allocation.inverse_equilibrated": "numpy.linalg.inv"},
    ),
    *_tested_by(
        _BLOCKS + "test_ratio_rule_satisfies_eq40_and_the_equality",
        {"allocation.solve_stacked": "exo_pin.control.allocation.allocate_ratio"},
    ),
    *_tested_by(
        _BLOCKS + "test_ratio_rule_rows_edge_cases",
        {"allocation.ratio_rows": "exo_pin.control.allocation.ratio_rule_rows"},
    ),
    *_tested_by(
        _BLOCKS + "test_double_support_jacobians_match_finite_differences",
        {
            "allocation.relative_columns": "exo_pin.control.allocation.double_support_ratio_rows",
            "allocation.leg_jacobians": "exo_pin.control.allocation.double_support_ratio_rows",
        },
    ),
    *_tested_by(
        _BLOCKS + "test_qp_returns_the_ratio_solution_when_no_bound_is_active",
        {"allocation.qp_data": "exo_pin.control.allocation.QPAllocator"},
    ),
    *_tested_by(
        "tests/test_qp_polish.py::test_the_kernel_matches_the_numpy_reference",
        {"polish.polish_active_set": "exo_pin.control.qp_polish.polish_reference"},
    ),
    # C2 and FARC: the references are their backend="reference" paths
    *_tested_by(
        _FAST + "test_closed_loop_contact_aware_allocation_matches_reference",
        {
            "arc.arc_before_allocation": "exo_pin.control.arc.AdaptiveRobustLowLevel",
            "arc.arc_after_allocation": "exo_pin.control.arc.AdaptiveRobustLowLevel",
        },
    ),
    *_tested_by(
        "tests/test_controllers.py::test_c2_fast_path_matches_reference",
        {"arc.c2_tick": "exo_pin.control.arc.AdaptiveRobustLowLevel"},
    ),
    *_tested_by(
        _FAST + "test_closed_loop_matches_reference",
        {
            "intent.invkine": "exo_pin.control.intent.ForceIntentInference",
            "intent.farc_intent": "exo_pin.control.intent.ForceIntentInference",
        },
    ),
    *_tested_by(
        "tests/test_farc_invkine.py::test_a_cuff_target_beyond_the_legs_reach_stops_the_knee_at_straight",
        {"intent.damped_step": "exo_pin.control.intent.ForceIntentInference"},
    ),
    *_tested_by(
        _FAST + "test_wearer_foot_loads_match_reference",
        {
            "plant.wearer_block": "exo_pin.human.wearer.plate_wrenches",
            "human.wearer_plate_force": "exo_pin.human.wearer.plate_wrenches",
        },
    ),
    *_tested_by(
        _FAST + "test_sliding_contact_derivative_matches_reference",
        {"linalg.kkt_solve_force_ws": "exo_pin.constrained.forward_dynamics"},
    ),
    *_tested_by(
        _BLOCKS + "test_compiled_filter_step_matches_the_numpy_update",
        {"filters.filter_step": "exo_pin.control.differentiator.StateVariableFilter.update"},
    ),
    *_tested_by(
        "tests/test_compiled_loop.py::test_compiled_loop_in_every_phase",
        {
            "loop.run_steps": "exo_pin.sim.simulate",
            "plant.planar_sim_step_in": "exo_pin.sim.simulate",
            "plant.planar_rk4_in": "exo_pin.plant.Plant",
            "plant.stage_views": "exo_pin.plant.Plant",
            "loop.cascade_tick": "exo_pin.control.controller.CascadeController",
        },
    ),
    *_tested_by(
        _FAST + "test_compiled_moment_arm_and_filtered_difference_are_bitwise_numpy",
        {"filters.filtered_difference": "exo_pin.control.differentiator.FilteredDifference.update"},
    ),
)
