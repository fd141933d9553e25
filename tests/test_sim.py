"""The closed-loop simulator: accuracy against scipy, invariants, faults, logs."""

from __future__ import annotations

import signal

import numpy as np
import pytest
from phase_states import STANCE, ConstantCommand, consistent_state
from scipy.integrate import solve_ivp

import exo_pin
from exo_pin import hydraulics as hy
from exo_pin import phases as P
from exo_pin import sim
from exo_pin.control import JointPDController
from exo_pin.exceptions import TerminationSignal


@pytest.fixture(scope="module")
def hyd():
    return hy.HydraulicParameters.from_toml()


def _lsp_plant(exo, hyd, human=None):
    plant = sim.Plant(exo, hyd, P.LSP, human=human)
    x0 = sim.static_initial_state(plant, exo.configuration(STANCE))
    return plant, x0


class Scripted(ConstantCommand):
    """Returns u, except that at t >= t_bad it does something bad (NaN, Ctrl-C)."""

    def __init__(self, u, t_bad, bad):
        super().__init__(u)
        self.t_bad, self.bad = t_bad, bad

    def step(self, t, measurement):
        if t >= self.t_bad:
            if self.bad == "nan":
                return np.full(6, np.nan)
            if self.bad == "signal_in_compiled_call":  # what numba raises when a handler did
                try:
                    raise TerminationSignal(signal.SIGTERM)
                except TerminationSignal as stop:
                    raise SystemError("CPUDispatcher returned a result with an exception set") from stop
            raise KeyboardInterrupt
        return self.u


U_OPEN = np.array([0.3, -0.2, 0.1, -0.1, 0.2, -0.3])


@pytest.mark.slow
def test_rk4_matches_radau_on_open_loop_run(exo, hyd):
    """RK4 at 1e-4 s vs solve_ivp Radau (rtol 1e-9) on 0.2 s of the full plant (LSP, constant valve
    command): every state agrees to 1e-6 relative (scale: each block's magnitude)."""
    plant, x0 = _lsp_plant(exo, hyd)
    opts = sim.SimulationOptions(duration=0.2, dt=1e-4, projection_tolerance=1.0, progress=False)
    res = sim.simulate(plant, ConstantCommand(U_OPEN), x0, opts)
    ref_plant, _ = _lsp_plant(exo, hyd)
    ref = solve_ivp(
        lambda t, x: ref_plant.derivative(t, x, U_OPEN), (0.0, 0.2), x0, method="Radau", rtol=1e-9, atol=1e-12
    )
    assert ref.success, ref.message
    x_ref, x_rk4 = ref.y[:, -1], res.final_state
    L = plant.layout
    for name in ("q", "v", "P1", "P2"):
        sl = getattr(L, name)
        scale = max(np.abs(x_ref[sl]).max(), 1e-3 if name in ("q", "v") else 1.0)
        err = np.abs(x_rk4[sl] - x_ref[sl]).max() / scale
        assert err < 1e-6, f"{name}: RK4 vs Radau relative error {err:.2e}"
    assert np.abs(x_ref[L.q] - x0[L.q]).max() > 1e-3, "the open-loop run should move the robot"


def test_pd_holds_the_stance_without_drift(exo, hyd, tmp_path):
    """A PD on the valves holds the Set 1 stance for 0.05 s: constraint residual stays ~0, log and metrics written."""
    plant, x0 = _lsp_plant(exo, hyd)
    res = sim.simulate(
        plant,
        JointPDController(kp=20, kd=0.5),
        x0,
        sim.SimulationOptions(duration=0.05, progress=False),
        out_dir=tmp_path,
    )
    assert res.metrics["constraint_residual_max"] < 1e-12
    assert np.abs(res.final_state[3:9] - STANCE).max() < 5e-3
    log = sim.SimulationLog.load_npz(tmp_path / "log.npz")
    assert log.n == 500 and log["q"].shape == (500, 9) and "q_desired" in log
    assert (tmp_path / "metrics.json").is_file()
    assert not list(tmp_path.glob(".*.tmp")), "temporary files left behind"


def test_log_decimation(exo, hyd):
    """log_every=10 keeps one sample in ten."""
    plant, x0 = _lsp_plant(exo, hyd)
    res = sim.simulate(
        plant,
        ConstantCommand(np.zeros(6)),
        x0,
        sim.SimulationOptions(duration=0.01, log_every=10, progress=False),
    )
    assert res.log.n == 10
    np.testing.assert_allclose(np.diff(res.log["t"]), 1e-3, atol=1e-12)


def _check_partial_log(tmp_path, error):
    assert error.log is not None and error.log.n > 0
    assert error.log_path == tmp_path / "log.npz"
    log = sim.SimulationLog.load_npz(error.log_path)
    assert log.n == error.log.n and np.isfinite(log["q"]).all()
    assert "failed" in log.meta
    assert not list(tmp_path.glob(".*.tmp")), "temporary files left behind"


def test_pressure_out_of_range_stops_with_partial_log(exo, hyd, tmp_path):
    """Retracting a cylinder fast with its valve shut compresses the cap chamber beyond P_s + margin."""
    plant, x0 = _lsp_plant(exo, hyd)
    L = plant.layout
    h = hy.moment_arm(hyd, x0[L.q][3:])
    x0[L.v][4] = -2.0 * np.sign(h[1])  # left knee: x_L' < 0 compresses chamber 1
    with pytest.raises(
        sim.PressureOutOfRangeError, match=r"chamber pressure out of \[0, 7\.500e\+06\] Pa at t=.* P[12]\[1\]"
    ) as info:
        sim.simulate(
            plant,
            ConstantCommand(np.zeros(6)),
            x0,
            sim.SimulationOptions(duration=0.05, progress=False),
            out_dir=tmp_path,
        )
    _check_partial_log(tmp_path, info.value)
    assert isinstance(info.value, RuntimeError) and isinstance(info.value, exo_pin.ExoPinError)


def test_nan_command_stops_with_partial_log(exo, hyd, tmp_path):
    plant, x0 = _lsp_plant(exo, hyd)
    with pytest.raises(sim.NonFiniteStateError, match="non-finite") as info:
        sim.simulate(
            plant,
            Scripted(np.zeros(6), 0.002, "nan"),
            x0,
            sim.SimulationOptions(duration=0.01, progress=False),
            out_dir=tmp_path,
        )
    _check_partial_log(tmp_path, info.value)
    assert info.value.log.n == 20


def test_constraint_drift_stops_with_partial_log(exo, hyd, tmp_path):
    """A state off its contacts by 1 mm violates max_constraint_residual at once."""
    plant, x0 = _lsp_plant(exo, hyd)
    x0[0] += 1e-3  # the left sole moves off its locked pose
    with pytest.raises(sim.ConstraintDriftError, match=r"constraint residual 1\.000e-03") as info:
        sim.simulate(
            plant,
            ConstantCommand(np.zeros(6)),
            x0,
            sim.SimulationOptions(duration=0.01, progress=False),
            out_dir=tmp_path,
        )
    _check_partial_log(tmp_path, info.value)


def _interrupted_run(plant, x0, how, tmp_path) -> sim.SimulationInterrupted:
    """A 0.01 s run whose controller is interrupted (``how``, see Scripted) at 3 ms: the error,
    once its partial log on disk has been checked."""
    with pytest.raises(sim.SimulationInterrupted) as info:
        sim.simulate(
            plant,
            Scripted(np.zeros(6), 0.003, how),
            x0,
            sim.SimulationOptions(duration=0.01, progress=False),
            out_dir=tmp_path,
        )
    _check_partial_log(tmp_path, info.value)
    return info.value


def test_interrupt_keeps_the_log(exo, hyd, tmp_path):
    """Ctrl-C during a run: SimulationInterrupted with the log so far on disk."""
    plant, x0 = _lsp_plant(exo, hyd)
    _interrupted_run(plant, x0, "interrupt", tmp_path)


def test_a_signal_inside_a_compiled_call_is_an_interrupt_not_a_crash(exo, hyd, tmp_path):
    """SIGTERM arriving while a numba kernel runs surfaces as a SystemError chained to the
    TerminationSignal (seen under exo-pin walk): it stops the run like the signal itself, with
    the log so far, and the exit code says SIGTERM; any other SystemError still propagates."""
    from exo_pin.cli_guard import exit_code

    plant, x0 = _lsp_plant(exo, hyd)
    err = _interrupted_run(plant, x0, "signal_in_compiled_call", tmp_path)
    assert exit_code(err) == 143, exit_code(err)

    class Broken(ConstantCommand):
        def step(self, t, measurement):
            raise SystemError("not an interrupt")

    with pytest.raises(SystemError, match="not an interrupt"):
        sim.simulate(plant, Broken(np.zeros(6)), x0, sim.SimulationOptions(duration=0.01, progress=False))


def test_phase_switch_applies_impact_and_closure(exo, hyd, rng):
    """Supervisor LSP -> DSP: the right sole locks where it is, J_c v = 0 afterwards, both phases logged."""
    q, _, _ = consistent_state(exo, P.DSP, rng, spread=0.0)
    plant = sim.Plant(exo, hyd, P.LSP)
    x0 = sim.static_initial_state(plant, q)
    x0[plant.layout.v][6:] = [0.2, -0.3, 0.1]  # the right leg moving at touch-down

    class SwitchAt:
        def phase(self, t, plant, x):
            return P.DSP if t >= 0.005 else plant.phase

    res = sim.simulate(
        plant,
        ConstantCommand(np.zeros(6)),
        x0,
        sim.SimulationOptions(duration=0.01, progress=False),
        supervisor=SwitchAt(),
    )
    assert res.metrics["phases"] == ["DSP", "LSP"]
    assert plant.phase is P.DSP
    pos, vel = plant.constraint_residual(res.final_state)
    assert pos < 1e-9 and vel < 1e-9


def test_same_run_twice_is_identical(exo, hyd):
    """Determinism: two runs of the same set-up give identical logs."""
    runs = []
    for _ in range(2):
        plant, x0 = _lsp_plant(exo, hyd)
        runs.append(
            sim.simulate(plant, JointPDController(), x0, sim.SimulationOptions(duration=0.01, progress=False))
        )
    for name in runs[0].log.names:
        np.testing.assert_array_equal(runs[0].log[name], runs[1].log[name], err_msg=name)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"duration": 0.0}, "duration: expected a positive number of seconds, got 0.0"),
        ({"duration": 1.0, "dt": -1e-4}, "dt: expected a positive number of seconds, got -0.0001"),
        ({"duration": 1.0, "control_period": 1.5e-4}, "control_period: expected a positive multiple of dt"),
        ({"duration": 1.0, "log_every": 0}, "log_every: expected an integer >= 1, got 0"),
    ],
)
def test_bad_options(kwargs, message):
    with pytest.raises(exo_pin.ParameterError) as info:
        sim.SimulationOptions(**kwargs)
    assert message in str(info.value)


def test_progress_bar_shows_when_asked(exo, hyd, capsys):
    plant, x0 = _lsp_plant(exo, hyd)
    sim.simulate(
        plant, ConstantCommand(np.zeros(6)), x0, sim.SimulationOptions(duration=0.002, progress=True)
    )
    assert "simulating" in capsys.readouterr().err


def test_closure_failure_stops_with_partial_log(exo, hyd, rng, tmp_path):
    """A closure that cannot converge during a run (the right sole's hold moved 2 m away, drift
    check disabled so the projection runs): a SimulationError naming the closure error, log kept."""
    q, _, _ = consistent_state(exo, P.DSP, rng, spread=0.0)
    plant = sim.Plant(exo, hyd, P.DSP)
    x0 = sim.static_initial_state(plant, q)

    class MoveTheHold(ConstantCommand):
        def step(self, t, measurement):
            if t >= 0.002:
                plant.contact_targets["r_sole"] = exo_pin.constrained.planar_target(2.0, 0.0, 0.0)
            return self.u

    opts = sim.SimulationOptions(duration=0.01, max_constraint_residual=1e9, progress=False)
    with pytest.raises(sim.SimulationError, match=r"UnreachableStanceError at t=0\.00") as info:
        sim.simulate(plant, MoveTheHold(np.zeros(6)), x0, opts, out_dir=tmp_path)
    _check_partial_log(tmp_path, info.value)


def test_qp_failure_stops_with_partial_log(exo, hyd, rng, tmp_path):
    """A torque-allocation QP that fails inside the controller (an infeasible virtual torque):
    the run stops with a SimulationError naming AllocationError and keeps the log."""
    from exo_pin.control.allocation import QPAllocator

    q, _, _ = consistent_state(exo, P.RHS, rng, spread=0.0)
    red = exo_pin.constrained.reduced_model(exo, P.RHS, q, np.zeros(9))
    h = hy.moment_arm(hyd, q[3:])
    qp = QPAllocator(hyd, 4)
    plant = sim.Plant(exo, hyd, P.RHS)
    x0 = sim.static_initial_state(plant, q)

    class AllocatesTooMuch(ConstantCommand):
        def step(self, t, measurement):
            if t >= 0.002:
                qp.solve(red.B, h, np.full(4, 1e5))  # 100 kN m: beyond every cylinder
            return self.u

    with pytest.raises(sim.SimulationError, match=r"AllocationError at t=0\.00") as info:
        sim.simulate(
            plant,
            AllocatesTooMuch(np.zeros(6)),
            x0,
            sim.SimulationOptions(duration=0.01, progress=False),
            out_dir=tmp_path,
        )
    _check_partial_log(tmp_path, info.value)
