"""The stance leg's hydraulic modes: their damping ratios from a linearisation of the plant
match the plant's measured free response, and the valve's null flow-pressure coefficient K_c
is what damps them (DESIGN.md section 5: without it, 0.07 and 0.035)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from phase_states import STANCE, ConstantCommand
from scipy.optimize import least_squares

from exo_pin import hydraulics as hy
from exo_pin import phases, sim
from exo_pin.linearisation import independent_states, linearise, resting_state


@pytest.fixture(scope="module")
def hyd():
    return hy.HydraulicParameters.from_toml()


def _stance_modes(A, count=2):
    """The ``count`` lowest-frequency oscillatory modes: (frequency [Hz], damping ratio,
    eigenvector (24,) complex), lowest first."""
    lam, V = np.linalg.eig(A)
    modes = [
        (abs(lam[i]) / (2 * math.pi), -lam[i].real / abs(lam[i]), V[:, i])
        for i in np.flatnonzero(lam.imag > 1e-3)
    ]
    return sorted(modes, key=lambda m: m[0])[:count]


def _measured(plant, x, u, shape, f_hz, duration):
    """(frequency [Hz], damping ratio) of the plant's free response from x + a 1e-4 rad
    displacement along the real part of a mode shape (a pure mode of the linearisation), held
    at u: the compiled plant simulated at 1e-4 s, a damped sinusoid a exp(-s t) cos(w t + p) + c
    fitted (least squares) to the joint that moves most, started from its FFT peak."""
    d = shape.real / np.abs(shape.real[:6]).max() * 1e-4
    x0 = x.copy()
    x0[independent_states(plant)] += d
    opts = sim.SimulationOptions(duration=duration, log_every=1, progress=False)
    log = sim.simulate(plant, ConstantCommand(u), x0, opts).log
    j = int(np.argmax(np.abs(d[:6])))
    t, y = log["t"], log["q"][:, 3 + j]
    spectrum = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(y.size)))
    w0 = 2 * math.pi * np.fft.rfftfreq(y.size, t[1] - t[0])[int(np.argmax(spectrum[1:])) + 1]

    def residual(p):
        a, s, w, ph, c = p
        return a * np.exp(-s * t) * np.cos(w * t + ph) + c - y

    fit = least_squares(residual, [d[j], 0.1 * w0, w0, 0.0, y[-1]], x_scale=[1e-4, 10.0, 10.0, 1.0, 1e-4])
    a, s, w, _, _ = fit.x
    assert np.abs(fit.fun).max() < 0.05 * abs(a), "the response is not one damped sinusoid"
    return math.hypot(s, w) / (2 * math.pi), s / math.hypot(s, w)


@pytest.mark.parametrize("with_K_c", [False, True], ids=["ideal valve", "datasheet K_c"])
def test_stance_mode_damping_matches_the_free_response(exo, hyd, with_K_c):
    """Left support at the Set 1 stance, valves at the openings that hold it (no human): the
    two lowest modes of the linearised plant (6 and 12 Hz, the stance leg's oil columns) have
    the damping ratio and frequency that the nonlinear plant's free response shows, to 1 %
    and 0.5 % (measured: 4 digits). Without K_c they are lightly damped (0.07 and 0.035, DESIGN.md section 5); the
    datasheet's K_c raises both above 0.15."""
    p = hyd if with_K_c else hyd.with_changes(null_flow_pressure_coefficient=0.0)
    plant = sim.Plant(exo, p, phases.LSP)
    rest = resting_state(sim.Plant(exo, p, phases.LSP, backend="reference"), exo.configuration(STANCE))
    assert rest.residual < 1e-6, f"no equilibrium found: residual {rest.residual:.2e}"
    x, u = rest.state, rest.command
    modes = _stance_modes(linearise(plant, x, u).A)
    for f_lin, zeta_lin, shape in modes:
        f_meas, zeta_meas = _measured(
            plant, x, u, shape, f_lin, duration=min(1.0, 8.0 / (zeta_lin * 2 * math.pi * f_lin))
        )
        assert abs(zeta_meas - zeta_lin) <= 0.01 * zeta_lin, (
            f"{f_lin:.1f} Hz mode: linearised damping ratio {zeta_lin:.4f}, free response {zeta_meas:.4f}"
        )
        assert abs(f_meas - f_lin) <= 0.005 * f_lin, f"mode at {f_lin:.2f} Hz measured at {f_meas:.2f} Hz"
    zetas = [m[1] for m in modes]
    if with_K_c:
        assert min(zetas) > 0.15, f"stance modes with the datasheet K_c still lightly damped: {zetas}"
    else:
        assert max(zetas) < 0.1, f"the ideal valve's stance modes: {zetas}"


def test_the_linearisation_is_for_left_support_only(exo, hyd):
    """independent_states names the LSP plant's joints and pressures; another phase, whose
    locked coordinates are not the base's, is refused with the phase named."""
    from exo_pin.exceptions import ParameterError

    plant = sim.Plant(exo, hyd, phases.LSP)
    assert list(independent_states(plant)) == [*range(3, 9), *range(12, 18), *range(18, 30)]
    with pytest.raises(ParameterError, match="DSP"):
        independent_states(sim.Plant(exo, hyd, phases.DSP))
