"""Bad input everywhere a user gives input: a named error (ExoPinError and the matching
built-in) with a one-line message naming the input; the CLI exits 2 with no traceback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import exo_pin
from exo_pin import cli, human, sim
from exo_pin import constrained as K
from exo_pin import hydraulics as hy
from exo_pin import phases as P
from exo_pin.control import ARCGains, FARCGains, PIDGains, build_controller
from exo_pin.interface import InterfaceParameters
from exo_pin.resources import default_hydraulics_path, scenarios_dir
from exo_pin.scenarios import load_scenario

EXO = exo_pin.ExoModel.from_urdf()
Q0 = EXO.configuration(exo_pin.joints_from_paper([-2.0, 0.5, -0.3, 0.3, -0.5, 2.0]))


def _file(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _scenario_variant(tmp_path, old, new):
    text = (scenarios_dir() / "set2_lsp.toml").read_text()
    assert old in text, old
    return _file(tmp_path, "bad_scenario.toml", text.replace(old, new, 1))


def _hydraulics_variant(tmp_path, old, new):
    text = default_hydraulics_path().read_text()
    assert old in text, old
    return _file(tmp_path, "bad_hydraulics.toml", text.replace(old, new, 1))


def _unreachable():
    targets = {"l_sole": K.planar_target(0, 0, 0), "r_sole": K.planar_target(1.5, 0, 0)}
    K.solve_closure(EXO, P.DSP, Q0, targets)


# (id, call(tmp_path), exception class, built-in it must also be, message fragment)
API_CASES = [
    (
        "urdf-missing",
        lambda d: exo_pin.ExoModel.from_urdf(d / "no.urdf"),
        exo_pin.FileMissingError,
        FileNotFoundError,
        "URDF file not found",
    ),
    (
        "urdf-not-xml",
        lambda d: exo_pin.ExoModel.from_urdf(_file(d, "x.urdf", "<robot")),
        exo_pin.ModelError,
        ValueError,
        "not well-formed XML",
    ),
    (
        "q-shape",
        lambda d: EXO.terms(np.zeros(7), np.zeros(9)),
        exo_pin.ShapeError,
        ValueError,
        "q: expected shape (9,), got (7,)",
    ),
    (
        "v-nan",
        lambda d: EXO.terms(Q0, np.full(9, np.nan)),
        exo_pin.NonFiniteError,
        ValueError,
        "v: expected finite values",
    ),
    (
        "q-inf",
        lambda d: EXO.frame_pose(np.full(9, np.inf), "back"),
        exo_pin.NonFiniteError,
        ValueError,
        "q: expected finite values",
    ),
    (
        "unknown-frame",
        lambda d: EXO.planar_jacobian(Q0, "knee"),
        exo_pin.UnknownNameError,
        KeyError,
        "unknown frame 'knee'",
    ),
    (
        "unknown-phase",
        lambda d: P.phase_by_name("DLS"),
        exo_pin.UnknownNameError,
        KeyError,
        "unknown phase 'DLS'",
    ),
    (
        "unknown-body",
        lambda d: EXO.with_added_mass("arm", 1.0),
        exo_pin.UnknownNameError,
        KeyError,
        "unknown body 'arm'",
    ),
    (
        "negative-mass",
        lambda d: EXO.with_added_mass("r_shank", -2.0),
        exo_pin.ParameterError,
        ValueError,
        "mass: expected a positive number",
    ),
    (
        "unreachable-stance",
        lambda d: _unreachable(),
        exo_pin.UnreachableStanceError,
        ValueError,
        "cannot be reached",
    ),
    (
        "arc-gain-sign",
        lambda d: ARCGains(K3=-100.0),
        exo_pin.ParameterError,
        ValueError,
        "ARCGains.K3: expected positive values",
    ),
    (
        "farc-gain-sign",
        lambda d: FARCGains(gamma=(-1.0,) * 9),
        exo_pin.ParameterError,
        ValueError,
        "FARCGains.gamma: expected values >= 0",
    ),
    (
        "pid-gain-sign",
        lambda d: PIDGains(ki=(-10.0,) * 6),
        exo_pin.ParameterError,
        ValueError,
        "PIDGains.ki: expected values >= 0",
    ),
    (
        "pid-gain-length",
        lambda d: PIDGains(kp=(10.0,) * 5),
        exo_pin.ParameterError,
        ValueError,
        "PIDGains.kp: expected 6 values, got 5",
    ),
    (
        "unknown-controller",
        lambda d: build_controller("PID"),
        exo_pin.UnknownNameError,
        KeyError,
        "unknown controller 'PID'",
    ),
    (
        "duration-zero",
        lambda d: sim.SimulationOptions(duration=0.0),
        exo_pin.ParameterError,
        ValueError,
        "duration: expected a positive number of seconds, got 0.0",
    ),
    (
        "dt-zero",
        lambda d: sim.SimulationOptions(duration=1.0, dt=0.0),
        exo_pin.ParameterError,
        ValueError,
        "dt: expected a positive number of seconds, got 0.0",
    ),
    (
        "interface-stiffness",
        lambda d: InterfaceParameters.uniform(-1e3, 50.0),
        exo_pin.ParameterError,
        ValueError,
        "stiffness",
    ),
    (
        "hydraulics-missing",
        lambda d: hy.HydraulicParameters.from_toml(d / "h.toml"),
        exo_pin.FileMissingError,
        FileNotFoundError,
        "hydraulics parameter file not found",
    ),
    (
        "hydraulics-bore",
        lambda d: hy.HydraulicParameters.from_toml(
            _hydraulics_variant(d, "bore_m = 0.025", "bore_m = -0.025")
        ),
        exo_pin.ParameterError,
        ValueError,
        "cylinder.bore_m",
    ),
    (
        "hydraulics-supply",
        lambda d: hy.HydraulicParameters.from_toml(
            _hydraulics_variant(d, "supply_pressure_Pa = 7.0e6", "supply_pressure_Pa = 1.0e4")
        ),
        exo_pin.ParameterError,
        ValueError,
        "supply.supply_pressure_Pa",
    ),
    (
        "scenario-unknown-key",
        lambda d: load_scenario(_scenario_variant(d, "duration_s = 8.0", "duration_s = 8.0\nspeed = 2")),
        exo_pin.ExoPinError,
        ValueError,
        "speed",
    ),
    (
        "scenario-negative-duration",
        lambda d: load_scenario(_scenario_variant(d, "duration_s = 8.0", "duration_s = -8.0")),
        exo_pin.ExoPinError,
        ValueError,
        "duration_s",
    ),
    (
        "scenario-phase",
        lambda d: load_scenario(_scenario_variant(d, 'phase = "LSP"', 'phase = "XSP"')),
        exo_pin.ExoPinError,
        ValueError,
        "phase",
    ),
    (
        "scenario-type",
        lambda d: load_scenario(_scenario_variant(d, "duration_s = 8.0", 'duration_s = "long"')),
        exo_pin.ExoPinError,
        ValueError,
        "duration_s",
    ),
    (
        "scenario-override",
        lambda d: load_scenario(
            scenarios_dir() / "set2_lsp.toml", ["interface.stiffness_translational_N_per_m=-5"]
        ),
        exo_pin.ExoPinError,
        ValueError,
        "stiffness_translational_N_per_m",
    ),
    (
        "human-unknown-reference",
        lambda d: human.paper_reference("walk"),
        exo_pin.UnknownNameError,
        KeyError,
        "walk",
    ),
]


@pytest.mark.parametrize(
    ("case", "call", "error", "builtin", "fragment"), API_CASES, ids=[c[0] for c in API_CASES]
)
def test_api_bad_input(tmp_path, case, call, error, builtin, fragment):
    with pytest.raises(error) as info:
        call(tmp_path)
    err = info.value
    assert isinstance(err, exo_pin.ExoPinError) and isinstance(err, builtin), type(err).__mro__
    message = str(err)
    assert fragment in message, message
    assert "\n" not in message, f"message is not one line: {message!r}"


CLI_CASES = [
    ("unknown-scenario", ["run", "no_such_scenario"]),
    ("bad-set-value", ["run", "set2_lsp", "--set", "duration_s=abc"]),
    ("bad-set-key", ["run", "set2_lsp", "--set", "nokey=1"]),
    ("bad-set-syntax", ["run", "set2_lsp", "--set", "duration_s"]),
    ("unknown-controller", ["run", "set2_lsp", "--controller", "C9"]),
    ("missing-urdf", ["info", "--urdf", "/nonexistent/exo.urdf"]),
    ("bad-jobs", ["reproduce", "--jobs", "0"]),
    ("missing-sweep-spec", ["sweep", "/nonexistent/spec.toml"]),
    ("unknown-flag", ["run", "set2_lsp", "--bogus"]),
]


@pytest.mark.parametrize(("case", "argv"), CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input_exits_2_with_one_line(capsys, case, argv):
    try:
        rc = cli.main(argv)
    except SystemExit as exit_:  # argparse's own errors
        rc = exit_.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, f"exit code {rc}, stderr {err}"
    assert err and "Traceback" not in "\n".join(err)
    assert any(line.startswith(("exo-pin: error:", "exo-pin ", "usage:")) for line in err), err
