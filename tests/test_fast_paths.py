"""The plant's compiled fast path (exo_pin._kernels.plant) against its reference path.

``Plant(..., backend="reference")`` is the plain composition of the public functions (hydraulics,
interface, KKT forward dynamics); the default fast path fuses the Pinocchio calls and does
the arithmetic in one compiled kernel per evaluation. They must agree to round-off: here
to 1e-9 relative, per block of the state (q, v, P1, P2, ...) and per logged signal.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from phase_states import ConstantCommand, consistent_state

import exo_pin
from exo_pin import hydraulics as hy
from exo_pin import phases as P
from exo_pin import sim
from exo_pin.human import HumanMotion
from exo_pin.interface import InterfaceParameters

RTOL = 1e-9
U_OPEN = np.array([0.3, -0.2, 0.1, -0.1, 0.2, -0.3])
BLOCKS = ("q", "v", "P1", "P2")


@pytest.fixture(scope="module")
def hyd():
    return hy.HydraulicParameters.from_toml()


@pytest.fixture(scope="module")
def humans(exo):
    return {name: HumanMotion.from_paper(exo, name, duration=0.05) for name in ("LSP", "DSP")}


def _rel(a, b) -> float:
    """max |a - b| relative to the scale of b (at least 1e-300)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _assert_state_close(plant, a, b, what):
    L = plant.layout
    names = (
        BLOCKS
        + (("x_v", "xdot_v") if L.valve_dynamics else ())
        + (("void1", "void2") if L.cavitation else ())
    )
    for name in names:
        sl = getattr(L, name)
        err = _rel(a[sl], b[sl])
        assert err <= RTOL, f"{what}, block {name}: fast vs reference relative error {err:.2e}"


def _backend(compiled: bool) -> str:
    return "compiled" if compiled else "reference"


def _plants(exo, hyd, phase, human, targets, **kwargs):
    fast = sim.Plant(exo, hyd, phase, human=human, contact_targets=targets, **kwargs)
    ref = sim.Plant(exo, hyd, phase, human=human, contact_targets=targets, backend="reference", **kwargs)
    return fast, ref


def _random_state(plant, q, v, rng):
    x = sim.static_initial_state(plant, q, v)
    L = plant.layout
    x[L.P1] += rng.normal(scale=3e5, size=6)  # off equilibrium: nonzero pressure rates
    x[L.P2] += rng.normal(scale=3e5, size=6)
    if L.valve_dynamics:
        x[L.x_v] = rng.uniform(-12.0, 12.0, 6)  # beyond the end stops too
        x[L.xdot_v] = rng.normal(scale=50.0, size=6)
    if L.cavitation:  # a few chambers cavitating (at P_v, with a void), the others liquid
        Pv = plant.hydraulics.vapour_pressure
        for pressure, void in ((L.P1, L.void1), (L.P2, L.void2)):
            open_ = rng.random(6) < 0.3
            x[void] = np.where(open_, rng.uniform(1e-9, 1e-6, 6), 0.0)
            x[pressure] = np.where(open_, Pv, x[pressure])
    return x


# ----------------------------------------------------------------------------- single evaluations
@pytest.mark.parametrize("phase", P.ALL_PHASES, ids=lambda p: p.name)
@pytest.mark.parametrize("with_human", [True, False], ids=["human", "no-human"])
def test_derivative_matches_reference(exo, hyd, humans, rng, phase, with_human):
    """Plant.derivative (and its outputs) at random consistent states: fast == reference to 1e-9."""
    human = humans["DSP" if phase is P.DSP else "LSP"] if with_human else None
    for trial in range(3):
        q, v, targets = consistent_state(exo, phase, rng)
        fast, ref = _plants(exo, hyd, phase, human, targets)
        x = _random_state(fast, q, v, rng)
        u = rng.uniform(-12.0, 12.0, 6)  # beyond the saturation too
        t = float(rng.choice([0.0, 0.0013, 0.02, 0.01234567]))  # on and off the human's grid
        out_f, out_r = {}, {}
        dx_f = fast.derivative(t, x, u, out_f)
        dx_r = ref.derivative(t, x, u, out_r)
        _assert_state_close(fast, dx_f, dx_r, f"{phase.name} trial {trial} derivative")
        for key in ("tau", "F_hm", "F_L", "F_R"):
            err = _rel(out_f[key], out_r[key])
            assert err <= RTOL, f"{phase.name}: output {key} relative error {err:.2e}"
        if with_human:
            np.testing.assert_array_equal(out_f["x_h"], out_r["x_h"])
        else:
            assert out_f["x_h"] is None and out_r["x_h"] is None
        df, dr = out_f["dynamics"], out_r["dynamics"]
        assert _rel(df.qdd, dr.qdd) <= RTOL
        assert _rel(df.contact_forces, dr.contact_forces) <= RTOL
        assert df.by_contact.keys() == dr.by_contact.keys()
        for frame in dr.by_contact:
            assert _rel(df.by_contact[frame], dr.by_contact[frame]) <= RTOL


@pytest.mark.parametrize("phase", [P.LSP, P.DSP, P.RHS], ids=lambda p: p.name)
def test_rk4_step_matches_reference(exo, hyd, humans, rng, phase):
    """One RK4 step: the fused stage updates give the reference's step to 1e-9."""
    human = humans["DSP" if phase is P.DSP else "LSP"]
    q, v, targets = consistent_state(exo, phase, rng)
    fast, ref = _plants(exo, hyd, phase, human, targets)
    x = _random_state(fast, q, v, rng)
    x_before = x.copy()
    a = fast.rk4_step(0.001, x, U_OPEN, 1e-4)
    b = ref.rk4_step(0.001, x, U_OPEN, 1e-4)
    np.testing.assert_array_equal(x, x_before)  # the input state is not touched
    _assert_state_close(fast, a, b, f"{phase.name} rk4 step")


def test_valve_dynamics_and_damping_match_reference(exo, hyd, humans, rng):
    """The second-order valve states, the cavitating chambers' voids and a damped interface
    take the same values on both paths."""
    hyd_v = hyd.with_changes(valve_dynamics=True)
    assert hyd_v.cavitation and hyd_v.null_flow_pressure_coefficient.min() > 0.0
    iface = InterfaceParameters.uniform(1e4, 500.0, 80.0, 3.0)
    q, v, targets = consistent_state(exo, P.LSP, rng)
    fast, ref = _plants(exo, hyd_v, P.LSP, humans["LSP"], targets, interface=iface)
    assert fast.layout.size == 54  # q, v, P1, P2, the spool (12), the voids (12)
    x = _random_state(fast, q, v, rng)
    _assert_state_close(fast, fast.derivative(0.002, x, U_OPEN), ref.derivative(0.002, x, U_OPEN), "valve")
    _assert_state_close(
        fast, fast.rk4_step(0.002, x, U_OPEN, 1e-4), ref.rk4_step(0.002, x, U_OPEN, 1e-4), "valve rk4"
    )


@pytest.mark.parametrize("phase", P.ALL_PHASES, ids=lambda p: p.name)
def test_interaction_and_constraint_residual_match_reference(exo, hyd, humans, rng, phase):
    """Plant.interaction and Plant.constraint_residual (used every step by simulate)."""
    q, v, targets = consistent_state(exo, phase, rng)
    fast, ref = _plants(exo, hyd, phase, humans["LSP"], targets)
    F_f, xh_f = fast.interaction(0.003, q, v)
    F_r, xh_r = ref.interaction(0.003, q, v)
    assert _rel(F_f, F_r) <= RTOL
    np.testing.assert_array_equal(xh_f, xh_r)
    x = sim.static_initial_state(fast, q, v)
    for _ in range(3):
        y = x.copy()
        y[:18] += rng.normal(scale=1e-4, size=18)  # off the constraints
        (p_f, v_f), (p_r, v_r) = fast.constraint_residual(y), ref.constraint_residual(y)
        assert abs(p_f - p_r) <= RTOL * p_r and abs(v_f - v_r) <= RTOL * v_r


@pytest.mark.parametrize("valve_dynamics", [False, True], ids=["sat", "spool"])
def test_cavitation_step_matches_reference(exo, hyd, humans, rng, valve_dynamics):
    """An RK4 step that opens voids (pressures crossing below P_v: the piston pulled out with
    the valve shut) and closes others (a void that the flow overfills): both paths end the
    step with the same consistent chambers (P >= P_v, voids >= 0, a void only at P_v) to 1e-9,
    on the planar kernel and on the layout without cavitation."""
    for cav in (True, False):
        p = hyd.with_changes(valve_dynamics=valve_dynamics, cavitation=cav)
        q, v, targets = consistent_state(exo, P.LSP, rng)
        fast, ref = _plants(exo, p, P.LSP, humans["LSP"], targets)
        x = _random_state(fast, q, v, rng)
        L = fast.layout
        h = hy.moment_arm(p, q[3:])
        v_fast = 3.0 * np.sign(h)  # every cylinder extends fast: the cap chambers empty, the rod ones fill
        if valve_dynamics:
            x[L.x_v], x[L.xdot_v] = 0.0, 0.0  # the spool at null
        x[L.P1] = p.vapour_pressure + 50.0  # just above P_v, liquid
        if cav:
            x[L.void1] = 0.0
        x[12:18] = v_fast  # LSP: the six joint rates are independent
        if cav:
            x[L.void2] = np.where(x[L.void2] > 0, 1e-12, 0.0)  # tiny voids: overfilled within the step
        a = fast.rk4_step(0.001, x, np.zeros(6), 1e-4)
        b = ref.rk4_step(0.001, x, np.zeros(6), 1e-4)
        _assert_state_close(fast, a, b, f"cavitation {cav} step")
        if cav:
            for P_, void in ((L.P1, L.void1), (L.P2, L.void2)):
                assert a[P_].min() >= p.vapour_pressure and a[void].min() >= 0.0
                assert np.all((a[void] == 0.0) | (a[P_] == p.vapour_pressure)), "a void away from P_v"
            opened = (x[L.void1] == 0.0) & (a[L.void1] > 0.0)
            assert opened.all(), f"the extending cylinders' cap chambers did not all cavitate: {a[L.void1]}"


def test_hydraulic_kernel_matches_public_functions(hyd, rng):
    """The compiled hydraulics (one pass) == joint_torques + friction_torques, pressure_derivatives."""
    from exo_pin._kernels.hydraulics import hydraulic_rhs

    for _ in range(20):
        qj = rng.uniform(hyd.lower_limits, hyd.upper_limits)
        vj = rng.normal(scale=2.0, size=6)
        P1 = rng.uniform(-1e5, 8e6, 6)  # beyond [P_r, P_s] too (signed square root)
        P2 = rng.uniform(-1e5, 8e6, 6)
        x_v = rng.uniform(-15.0, 15.0, 6)
        tau, P1_dot, P2_dot = np.empty(6), np.empty(6), np.empty(6)
        hydraulic_rhs(hyd.packed, qj, vj, P1, P2, x_v, tau, P1_dot, P2_dot)
        ref = hy.pressure_derivatives(hyd, qj, vj, P1, P2, x_v)
        tau_ref = hy.joint_torques(hyd, qj, P1, P2) + hy.friction_torques(hyd, qj, vj)
        assert _rel(tau, tau_ref) <= 1e-12
        assert _rel(P1_dot, ref.P1_dot) <= 1e-12 and _rel(P2_dot, ref.P2_dot) <= 1e-12


@pytest.fixture(scope="module")
def exo_without_planar_kernel():
    """The exoskeleton with a vanishing out-of-plane gravity component (1e-12 m/s^2 along z):
    the planar kernel refuses it (planar_tree is None), so the plant's fast path is the stage
    on Pinocchio's arrays (exo_pin._kernels.pinocchio_stage); its motion in the plane is the
    exoskeleton's."""
    import pinocchio as pin

    robot = exo_pin.ExoModel.from_urdf()
    g = np.array(robot.model.gravity.linear)
    g[2] = 1e-12
    robot.model.gravity = pin.Motion(np.concatenate((g, np.zeros(3))))
    assert robot.planar and robot.planar_tree is None
    return robot


@pytest.mark.parametrize("phase", [P.LSP, P.DSP, P.RHS], ids=lambda p: p.name)
def test_pinocchio_fed_stage_matches_reference(
    exo_without_planar_kernel, hyd, humans, rng, phase, monkeypatch
):
    """For a robot the planar kernel does not cover, the fast path evaluates each stage in one
    compiled call on Pinocchio's arrays (plant_stage), the interface wrench (interface_wrench)
    and the constraint residual (constraint_residual) likewise: the derivative and its outputs,
    an RK4 step, Plant.interaction and Plant.constraint_residual equal the reference's to 1e-9."""
    from exo_pin._kernels import pinocchio_stage as kps

    calls = dict.fromkeys(("plant_stage", "interface_wrench", "constraint_residual"), 0)

    def counting(name, kernel):
        def counted(*args):
            calls[name] += 1
            return kernel(*args)

        return counted

    for name in calls:
        monkeypatch.setattr(kps, name, counting(name, getattr(kps, name)))
    robot = exo_without_planar_kernel
    human = humans["DSP" if phase is P.DSP else "LSP"]
    q, v, targets = consistent_state(robot, phase, rng)
    fast, ref = _plants(robot, hyd, phase, human, targets)
    x = _random_state(fast, q, v, rng)
    u = rng.uniform(-12.0, 12.0, 6)
    out_f, out_r = {}, {}
    _assert_state_close(
        fast, fast.derivative(0.0013, x, u, out_f), ref.derivative(0.0013, x, u, out_r), "stage"
    )
    for key in ("tau", "F_hm", "F_L", "F_R"):
        err = _rel(out_f[key], out_r[key])
        assert err <= RTOL, f"{phase.name}: output {key} relative error {err:.2e}"
    _assert_state_close(
        fast, fast.rk4_step(0.001, x, U_OPEN, 1e-4), ref.rk4_step(0.001, x, U_OPEN, 1e-4), "rk4"
    )
    F_f, xh_f = fast.interaction(0.003, q, v)
    F_r, xh_r = ref.interaction(0.003, q, v)
    assert _rel(F_f, F_r) <= RTOL
    np.testing.assert_array_equal(xh_f, xh_r)
    y = x.copy()
    y[:18] += rng.normal(scale=1e-4, size=18)  # off the constraints
    (p_f, v_f), (p_r, v_r) = fast.constraint_residual(y), ref.constraint_residual(y)
    assert abs(p_f - p_r) <= RTOL * p_r and abs(v_f - v_r) <= RTOL * v_r
    assert not fast.compiled.on_planar_kernel, "the planar kernel ran"
    assert (
        calls["plant_stage"] >= 5 and calls["interface_wrench"] >= 1 and calls["constraint_residual"] >= 1
    ), calls


# ----------------------------------------------------------------------------- failures
def test_non_finite_state_raises_the_reference_error(exo, hyd, humans, rng):
    """A NaN in the state: the fast path hands over to the reference, which raises as before."""
    q, v, targets = consistent_state(exo, P.LSP, rng)
    for human in (humans["LSP"], None):
        fast, ref = _plants(exo, hyd, P.LSP, human, targets)
        x = sim.static_initial_state(fast, q, v)
        x[10] = np.nan
        errors = []
        for plant in (fast, ref):
            with pytest.raises(exo_pin.ExoPinError) as info:
                plant.derivative(0.0, x, U_OPEN)
            errors.append((type(info.value), str(info.value)))
        assert errors[0] == errors[1]


def test_backend_seam_refuses_what_it_cannot_take(exo, hyd, humans, rng):
    """The backend is chosen at construction: an unknown one and a disturbance (not supported
    yet) are refused on both; a phase with three contacts is refused by the compiled plant at
    construction and at a switch (which keeps the old phase), and taken by the reference."""
    q, v, targets = consistent_state(exo, P.LSP, rng)
    with pytest.raises(exo_pin.ParameterError, match="backend: expected one of compiled, reference"):
        sim.Plant(exo, hyd, P.LSP, backend="fast")
    for backend in ("compiled", "reference"):
        with pytest.raises(exo_pin.ParameterError, match="disturbances are not supported"):
            sim.Plant(exo, hyd, P.LSP, human=humans["LSP"], disturbance=np.zeros, backend=backend)
    three = P.Phase(
        "L+R2",
        "left flat, right heel and toe apart",
        (
            P.Contact("l_sole", P.FLAT, "left"),
            P.Contact("r_heel", P.POINT, "right"),
            P.Contact("r_toe", (1,), "right"),
        ),
        (3, 4, 5),
    )
    with pytest.raises(exo_pin.ParameterError, match=r"phase L\+R2 has 3 contacts.*backend='reference'"):
        sim.Plant(exo, hyd, three)
    plant = sim.Plant(exo, hyd, P.LSP, human=humans["LSP"], contact_targets=targets)
    x = sim.static_initial_state(plant, q, v)
    with pytest.raises(exo_pin.ParameterError, match="3 contacts"):
        plant.switch_phase(three, x)
    assert plant.phase is P.LSP
    assert sim.Plant(exo, hyd, three, backend="reference").phase is three


def test_farc_takes_its_differentiator_at_construction(exo, hyd, humans):
    """FARC builds its differentiator from the factory it was given and feeds it every sample
    on either backend; the compiled backend refuses one without ``update_compiled`` (at reset,
    with a message naming the fix), the reference takes it."""
    from exo_pin.control.differentiator import StateVariableFilter
    from exo_pin.control.presets import build_controller

    human = humans["LSP"]
    h0 = human.at(0.0)
    made = []

    class Counting(StateVariableFilter):
        calls = 0

        def update(self, x):
            self.calls += 1
            return super().update(x)

        def update_compiled(self, x):
            self.calls += 1
            return super().update_compiled(x)

    class NumpyOnly(Counting):
        update_compiled = None

    def factory(cls):
        def make(size, order, bandwidth, dt):
            made.append(cls(size, order, bandwidth, dt))
            return made[-1]

        return make

    ticks = round(0.002 / 1e-4)
    for cls, backend in ((Counting, "compiled"), (Counting, "reference"), (NumpyOnly, "reference")):
        plant = sim.Plant(exo, hyd, human.phase, human=human, backend=backend)
        x0 = sim.static_initial_state(plant, np.array(h0.q), np.array(h0.v))
        ctrl = build_controller("FARC+C2", differentiator=factory(cls), backend=backend)
        sim.simulate(plant, ctrl, x0, sim.SimulationOptions(duration=0.002, progress=False))
        assert ctrl.high.filter is made[-1] and made[-1].calls == ticks, (
            cls.__name__,
            backend,
            made[-1].calls,
        )
    plant = sim.Plant(exo, hyd, human.phase, human=human)
    x0 = sim.static_initial_state(plant, np.array(h0.q), np.array(h0.v))
    ctrl = build_controller("FARC+C2", differentiator=factory(NumpyOnly))
    with pytest.raises(exo_pin.ParameterError, match="has no update_compiled; use backend='reference'"):
        sim.simulate(plant, ctrl, x0, sim.SimulationOptions(duration=0.002, progress=False))


def _sliding_phases(exo):
    """Contact states with sliding contacts (exo_pin.contact.UnilateralContact, mu 0.8)."""
    from exo_pin.contact import ContactState, FootContact, UnilateralContact

    model = UnilateralContact(exo, 0.8)
    states = (
        ContactState((FootContact(True, True, 1), FootContact())),  # left flat sliding forward
        ContactState((FootContact(True, False, -1), FootContact())),  # left heel sliding back
        ContactState((FootContact(True, True), FootContact(False, True, 1))),  # right toe slides
        ContactState((FootContact(True, True, -1), FootContact(True, True, -1))),  # both flat slide
    )
    return [model.phase_of(s) for s in states]


@pytest.mark.parametrize("k", range(4))
def test_sliding_contact_derivative_matches_reference(exo, hyd, humans, rng, k):
    """Phases with sliding contacts (a force J_f^T lambda apart from J_c: the non-symmetric
    KKT kernel, kkt_solve_force_ws): the compiled derivative and its outputs equal the
    reference's to 1e-9, and on each foot the ground's tangential force is the friction
    coefficient times its normal force."""
    phase = _sliding_phases(exo)[k]
    assert phase.sliding
    for trial in range(3):
        q, v, targets = consistent_state(exo, phase, rng)
        fast, ref = _plants(exo, hyd, phase, humans["LSP"], targets)
        x = _random_state(fast, q, v, rng)
        u = rng.uniform(-12.0, 12.0, 6)
        out_f, out_r = {}, {}
        dx_f, dx_r = fast.compiled.derivative(0.0013, x, u, out_f), ref.derivative(0.0013, x, u, out_r)
        assert dx_f is not None, f"{phase.name}: the compiled kernel did not finish"
        _assert_state_close(fast, dx_f, dx_r, f"{phase.name} trial {trial} derivative")
        for key in ("tau", "F_hm", "F_L", "F_R"):
            err = _rel(out_f[key], out_r[key])
            assert err <= RTOL, f"{phase.name}: output {key} relative error {err:.2e}"
        for c in phase.contacts:
            F = out_r["F_L"] if c.foot == "left" else out_r["F_R"]
            if c.friction:
                assert abs(F[0] - c.friction * F[1]) <= 1e-9 * abs(F[1]), (phase.name, F)
        assert _rel(out_f["dynamics"].contact_forces, out_r["dynamics"].contact_forces) <= RTOL


@pytest.fixture(scope="module")
def walk_with_wearer(exo):
    from exo_pin.human import WalkingMotion, WalkingPattern
    from exo_pin.human.wearer import WearerLoad

    walk = WalkingMotion.build(exo, WalkingPattern(steps=2), dt=1e-4)
    return walk, WearerLoad(walk, 75.0, exo)


def test_wearer_foot_loads_match_reference(exo, hyd, rng, walk_with_wearer):
    """The wearer's weight on the foot plates (exo_pin.human.wearer): at states across the
    walk's phases the compiled derivative and RK4 step equal the reference's to 1e-9; the load
    reaches the ground (the stance foot's normal force grows by it) (the schedule itself:
    tests/test_wearer.py). Where the loaded
    feet are flat on the ground, the ground carries the whole load at once."""
    from exo_pin.interface import InterfaceParameters

    walk, loads = walk_with_wearer
    iface = InterfaceParameters.uniform(1e4, 500.0)
    for t in (0.0, 0.3, 0.5, 0.56, 0.62):
        phase = P.phase_by_name(walk.phase_name_at(t))
        h = walk.at(t)
        plants = [
            sim.Plant(exo, hyd, phase, human=walk, interface=iface, foot_loads=f, backend=b)
            for f, b in ((loads, "compiled"), (loads, "reference"), (None, "reference"))
        ]
        x = sim.static_initial_state(plants[0], np.array(h.q), np.array(h.v))
        x[18:30] += rng.normal(scale=2e5, size=12)
        u = rng.uniform(-3.0, 3.0, 6)
        outs = [{}, {}, {}]
        dx = [p.derivative(t, x, u, o) for p, o in zip(plants, outs, strict=True)]
        _assert_state_close(plants[0], dx[0], dx[1], f"t={t} derivative with foot loads")
        _assert_state_close(
            plants[0], plants[0].rk4_step(t, x, u, 1e-4), plants[1].rk4_step(t, x, u, 1e-4), f"t={t} rk4"
        )
        np.testing.assert_array_equal(outs[1]["F_hm"], outs[2]["F_hm"])  # not part of the measured F_hm
        assert np.abs(outs[0]["F_hm"] - outs[1]["F_hm"]).max() <= RTOL * max(
            1.0, np.abs(outs[1]["F_hm"]).max()
        )
        if all(tuple(c.rows) == P.FLAT for c in phase.contacts):  # a pinned heel or toe lets it rotate
            total = outs[1]["F_L"][1] + outs[1]["F_R"][1] - outs[2]["F_L"][1] - outs[2]["F_R"][1]
            assert abs(total - loads.at(t).force.sum()) < 1e-6 * max(1.0, loads.at(t).force.sum()), (t, total)


# ----------------------------------------------------------------------------- full runs
def _run(exo, hyd, human, fast: bool, u, duration=0.02):
    plant = sim.Plant(exo, hyd, human.phase, human=human, backend=_backend(fast))
    h0 = human.at(0.0)
    x0 = sim.static_initial_state(plant, np.array(h0.q), np.array(h0.v))
    opts = sim.SimulationOptions(duration=duration, progress=False)
    return sim.simulate(plant, ConstantCommand(u), x0, opts)


@pytest.mark.parametrize("name", ["LSP", "DSP"])
def test_short_run_logs_match_reference(exo, hyd, humans, name):
    """0.02 s of simulate with a constant valve command and the human attached: the fast and
    reference logs agree to 1e-9 (relative to each signal's scale)."""
    u = 0.5 * U_OPEN
    fast = _run(exo, hyd, humans[name], True, u)
    ref = _run(exo, hyd, humans[name], False, u)
    assert fast.log.n == ref.log.n == 200
    assert fast.log.names == ref.log.names
    for key in ref.log.names:
        a, b = fast.log[key], ref.log[key]
        if key == "constraint_residual":  # round-off itself: compare absolutely
            assert np.nanmax(np.abs(a - b)) <= 1e-12
            continue
        if key == "phase":
            np.testing.assert_array_equal(a, b)
            continue
        err = _rel(np.nan_to_num(a), np.nan_to_num(b))
        assert err <= RTOL, f"{name}: log signal {key} relative error {err:.2e}"
    _assert_state_close(sim.Plant(exo, hyd, humans[name].phase), fast.final_state, ref.final_state, "final")
    assert np.abs(fast.final_state[:9] - humans[name].at(0.0).q).max() > 1e-5, "the run should move"


def test_phase_switch_run_matches_reference(exo, hyd, rng):
    """A run that switches LSP -> DSP (impact map, closure, new contacts): same log on both paths."""
    q, _, _ = consistent_state(exo, P.DSP, rng, spread=0.0)

    class SwitchAt:
        def phase(self, t, plant, x):
            return P.DSP if t >= 0.005 else plant.phase

    logs = []
    for fast in (True, False):
        plant = sim.Plant(exo, hyd, P.LSP, backend=_backend(fast))
        x0 = sim.static_initial_state(plant, q)
        x0[plant.layout.v][6:] = [0.2, -0.3, 0.1]
        opts = sim.SimulationOptions(duration=0.01, progress=False)
        logs.append(sim.simulate(plant, ConstantCommand(np.zeros(6)), x0, opts, supervisor=SwitchAt()).log)
    np.testing.assert_array_equal(logs[0]["phase"], logs[1]["phase"])
    for key in ("q", "v", "P1", "P2", "tau", "F_L", "F_R"):
        err = _rel(logs[0][key], logs[1][key])
        assert err <= RTOL, f"log signal {key} relative error {err:.2e}"


def test_fast_path_follows_changes_to_the_plant(exo, hyd, humans, rng):
    """Reassigning the human, the interface or a contact target is seen at the next call."""
    q, v, targets = consistent_state(exo, P.LSP, rng)
    fast, ref = _plants(exo, hyd, P.LSP, humans["LSP"], dict(targets))
    x = _random_state(fast, q, v, rng)
    fast.derivative(0.0, x, U_OPEN)  # fill the caches
    for plant in (fast, ref):
        plant.interface = InterfaceParameters.uniform(2e4, 100.0)
    _assert_state_close(fast, fast.derivative(0.0, x, U_OPEN), ref.derivative(0.0, x, U_OPEN), "interface")
    for plant in (fast, ref):
        plant.human = None
    _assert_state_close(fast, fast.derivative(0.0, x, U_OPEN), ref.derivative(0.0, x, U_OPEN), "no human")
    y = x.copy()
    y[:18] += 1e-5
    for plant in (fast, ref):  # an SE3 target changed in place
        plant.contact_targets["l_sole"].translation = plant.contact_targets["l_sole"].translation + 1e-3
    (p_f, v_f), (p_r, v_r) = fast.constraint_residual(y), ref.constraint_residual(y)
    assert abs(p_f - p_r) <= RTOL * p_r and abs(v_f - v_r) <= RTOL * v_r


def test_exo_interaction_state_is_unchanged(exo, rng):
    """exo_interaction_state (compiled copy of the entries) equals the placements and LWA
    velocities read directly from Pinocchio, bit for bit."""
    import pinocchio as pin

    from exo_pin.interface import exo_interaction_state
    from exo_pin.model import INTERACTION_FRAMES

    for _ in range(20):
        q = exo.configuration(rng.uniform(-1.5, 1.5, 6), base=rng.uniform(-2.0, 2.0, 3))
        v = rng.normal(size=9)
        state = exo_interaction_state(exo, q, v)
        pin.forwardKinematics(exo.model, exo.data, q, v)
        for k, name in enumerate(INTERACTION_FRAMES):
            fid = exo.frame_id(name)
            M = pin.updateFramePlacement(exo.model, exo.data, fid)
            w = pin.getFrameVelocity(exo.model, exo.data, fid, pin.LOCAL_WORLD_ALIGNED).vector
            R = M.rotation
            expected = [M.translation[0], M.translation[1], math.atan2(R[1, 0], R[0, 0])]
            np.testing.assert_array_equal(state.poses[3 * k : 3 * k + 3], expected)
            np.testing.assert_array_equal(state.velocities[3 * k : 3 * k + 3], w[[0, 1, 5]])


# ----------------------------------------------------------------------------- closed loop
class _SwayingHuman:
    """A human whose interaction poses sway about the exoskeleton's initial ones (for phases
    without a paper trajectory): x_h(t) = x_h0 + a sin(w t), per component."""

    def __init__(self, poses0, amplitude, omega=2 * math.pi * 2.0):
        self.p0, self.a, self.w = np.asarray(poses0, dtype=float), np.asarray(amplitude, dtype=float), omega

    def at(self, t):
        from exo_pin.human import HumanSample

        s, c = math.sin(self.w * t), math.cos(self.w * t)
        return HumanSample(self.p0 + self.a * s, self.a * self.w * c, None, None)


def _closed_loop(exo, hyd, phase, human, x0_q, x0_v, targets, controller_name, fast, duration, gains=None):
    from exo_pin.control.presets import build_controller

    plant = sim.Plant(exo, hyd, phase, human=human, contact_targets=targets, backend=_backend(fast))
    x0 = sim.static_initial_state(plant, x0_q, x0_v)
    ctrl = build_controller(controller_name, gains=gains, backend=_backend(fast))
    opts = sim.SimulationOptions(duration=duration, progress=False)
    result = sim.simulate(plant, ctrl, x0, opts)
    if fast:  # the compiled paths did run
        assert plant.compiled.on_planar_kernel, "the plant's planar step did not run"
        assert ctrl.high._spec is not None, "FARC's compiled update did not run"
        if controller_name.endswith("C2") and phase.name in ("LSP", "DSP") and gains is None:
            assert ctrl.low._tick is not None, "C2's fused tick did not run"
    return result


def _assert_logs_close(a, b, what, tol=RTOL):
    assert a.log.n == b.log.n and a.log.names == b.log.names, what
    for key in b.log.names:
        x, y = a.log[key], b.log[key]
        if key == "constraint_residual":  # round-off itself: compare absolutely
            assert np.nanmax(np.abs(x - y)) <= 1e-12, f"{what}: constraint residual differs"
            continue
        if key == "phase":
            np.testing.assert_array_equal(x, y)
            continue
        err = _rel(np.nan_to_num(x), np.nan_to_num(y))
        assert err <= tol, (
            f"{what}: log signal {key}: fast vs reference relative error {err:.2e} (tolerance {tol:.1e})"
        )


#: Horizon of the closed-loop comparisons [s]. The closed loop itself amplifies round-off:
#: C2's command is ~1e6 V/rad sensitive to the measured angles (high-gain backstepping, the
#: backward difference of P_Ld, FARC's 1500 rad/s differentiator), so that in the *same* code
#: one ulp more on the initial ankle angle moves the valve command by 1.4e-9 of its scale
#: after 0.02 s (measured, FARC+C2 in LSP). Two implementations that differ in round-off can
#: agree to 1e-9 only over a horizon shorter than that; signals that start at zero (the
#: desired velocity) need some ticks to build the scale they are compared with.
HORIZON = {"FARC+C2": 0.005, "FARC+C1": 0.01}


@pytest.mark.parametrize("controller", ["FARC+C2", "FARC+C1"])
@pytest.mark.parametrize("name", ["LSP", "DSP"])
def test_closed_loop_matches_reference(exo, hyd, humans, controller, name):
    """A short closed-loop run (:data:`HORIZON`) of FARC over C2 / C1 with the paper's human:
    the fast paths (plant on the planar kernel, FARC, C2, the reduced model) and the reference
    paths (Pinocchio and numpy) give the same log, every signal, to 1e-9 of its scale -- or, where
    the closed loop amplifies round-off beyond that, to twice what one ulp on the initial ankle
    angle does to the reference run itself (measured, FARC+C2 LSP with the tuned presets:
    3.5e-9; the two paths differ by 1.7e-9). A real mismatch is orders of magnitude larger."""
    human = humans[name]
    h0 = human.at(0.0)
    q0, v0 = np.array(h0.q), np.array(h0.v)
    runs = [
        _closed_loop(exo, hyd, human.phase, human, q0, v0, None, controller, fast, HORIZON[controller])
        for fast in (True, False)
    ]
    q_ulp = q0.copy()
    q_ulp[3] = np.nextafter(q_ulp[3], 1.0)
    nudged = _closed_loop(
        exo, hyd, human.phase, human, q_ulp, v0, None, controller, False, HORIZON[controller]
    )
    floor = max(
        _rel(np.nan_to_num(nudged.log[k]), np.nan_to_num(runs[1].log[k])) for k in ("q", "v", "u", "F_hm")
    )
    _assert_logs_close(runs[0], runs[1], f"{controller} {name}", tol=max(RTOL, 2.0 * floor))
    assert np.abs(runs[1].log["F_hm"]).max() > 1e-3, "the human should load the interface"


def test_closed_loop_point_contact_phase_matches_reference(exo, hyd, rng):
    """FARC+C2 in right heel strike (a flat foot and a point contact, QP allocation): same log."""
    from exo_pin.interface import exo_interaction_state

    q, v, targets = consistent_state(exo, P.RHS, rng)
    v = np.zeros(9)
    poses0 = exo_interaction_state(exo, q, v).poses
    human = _SwayingHuman(poses0, [1e-3, 5e-4, 2e-3, 0.0, 0.0, 0.0, 5e-4, 5e-4, 2e-3])  # mm, mrad
    runs = [
        _closed_loop(exo, hyd, P.RHS, human, q, v, dict(targets), "FARC+C2", fast, HORIZON["FARC+C2"])
        for fast in (True, False)
    ]
    _assert_logs_close(runs[0], runs[1], "FARC+C2 RHS")
    assert np.abs(runs[1].log["F_hm"]).max() > 1e-3


@pytest.mark.parametrize("name", ["RHS", "DSP"])
def test_closed_loop_contact_aware_allocation_matches_reference(exo, hyd, rng, name):
    """FARC+C2 with the walk's C2 gains (contact-aware QP allocation, impact-aware observer
    reset) in heel strike and double support: the compiled kernels around the allocation and
    the numpy reference give the same log (the fused tick does not cover the QP)."""
    from exo_pin.interface import exo_interaction_state
    from exo_pin.walk import walk_gain_overrides

    phase = P.phase_by_name(name)
    q, v, targets = consistent_state(exo, phase, rng)
    v = np.zeros(9)
    poses0 = exo_interaction_state(exo, q, v).poses
    human = _SwayingHuman(poses0, [1e-3, 5e-4, 2e-3, 0.0, 0.0, 0.0, 5e-4, 5e-4, 2e-3])  # mm, mrad
    gains = walk_gain_overrides()
    runs = [
        _closed_loop(exo, hyd, phase, human, q, v, dict(targets), "FARC+C2", fast, HORIZON["FARC+C2"], gains)
        for fast in (True, False)
    ]
    _assert_logs_close(runs[0], runs[1], f"FARC+C2 {name}, contact-aware")
    assert np.abs(runs[1].log["F_hm"]).max() > 1e-3


def test_compiled_moment_arm_and_filtered_difference_are_bitwise_numpy(hyd, rng):
    """hydraulics.moment_arm and FilteredDifference.update take compiled paths for (6,)
    float arrays; they repeat numpy's operations, so the results are identical bit for bit."""
    from exo_pin.control.differentiator import FilteredDifference

    for _ in range(50):
        q = rng.uniform(hyd.lower_limits, hyd.upper_limits)
        np.testing.assert_array_equal(hy.moment_arm(hyd, q), hy.length_and_moment_arm(hyd, q)[1])
    fast, ref = FilteredDifference(6, 1e-4), FilteredDifference(6, 1e-4)
    x0 = rng.normal(size=6)
    fast.reset(x0)
    ref.reset(x0)
    for _ in range(50):
        x = rng.normal(size=6)
        a = fast.update(x)
        ref.v *= ref.alpha  # the numpy transcription of the update
        ref.v += (1.0 - ref.alpha) / ref.dt * (x - ref.x_prev)
        ref.x_prev[:] = x
        np.testing.assert_array_equal(a, ref.v)
        np.testing.assert_array_equal(fast.x_prev, ref.x_prev)


def test_human_grid_sampling_is_bitwise_human_motion_at(humans, rng):
    """The compiled plant step samples a HumanMotion on its grid (exo_pin._kernels.human.
    human_sample): on and off the grid it gives HumanMotion.at(t) bit for bit; outside the
    grid it refuses (HumanMotion.at raises there)."""
    from exo_pin._kernels.human import human_sample

    human = humans["LSP"]
    pose, vel = np.empty(9), np.empty(9)
    times = [0.0, 1e-4, 0.5e-4, 0.0123, 0.02 + 0.5e-4, human.t_end, *rng.uniform(0.0, human.t_end, 200)]
    for t in times:
        assert human_sample(human.poses, human.velocities, human.inv_spacing, float(t), pose, vel)
        h = human.at(float(t))
        np.testing.assert_array_equal(pose, h.poses, err_msg=f"poses at t={t}")
        np.testing.assert_array_equal(vel, h.velocities, err_msg=f"velocities at t={t}")
    for t in (-1e-3, human.t_end + 1e-3, math.nan):
        assert not human_sample(human.poses, human.velocities, human.inv_spacing, t, pose, vel)
        with pytest.raises(exo_pin.ParameterError):
            human.at(t)


def test_fused_c2_tick_raises_the_reference_error(exo, hyd, humans):
    """Where the fused C2 tick cannot allocate (a zero moment arm: B_r h singular), it raises
    the reference path's error, type and message."""
    from exo_pin.control.arc import AdaptiveRobustLowLevel
    from exo_pin.control.controller import ControllerContext, DesiredMotion, Measurement

    human = humans["LSP"]
    h0 = human.at(0.0)
    q = np.array(h0.q)
    bad = hyd.with_changes()
    offset = np.array(bad.pivot_angle_offset, dtype=float)
    offset[2] = -float(bad.direction_sign[2]) * q[5]  # phi = 0 at q: zero moment arm at the hip
    object.__setattr__(bad, "pivot_angle_offset", offset)  # past the range checks, on purpose
    plant = sim.Plant(exo, hyd, P.LSP, human=human)
    x = sim.static_initial_state(plant, q)
    m = Measurement(0.0, q, x[18:24], x[24:30], np.zeros(9), P.LSP.foot_switches, P.LSP)
    desired = DesiredMotion(q, np.zeros(9), np.zeros(9))
    errors = []
    for fast in (True, False):
        c2 = AdaptiveRobustLowLevel(backend=_backend(fast))
        c2.reset(ControllerContext(exo, bad, P.LSP, 1e-4, m, dict(plant.contact_targets)))
        assert (c2._tick is not None) == fast
        with pytest.raises(exo_pin.ExoPinError) as info:
            c2.command(0.0, m, desired)
        errors.append((type(info.value), str(info.value)))
    assert errors[0] == errors[1]
    assert "allocate_square" in errors[0][1]
