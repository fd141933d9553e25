"""The exo-pin command line: list, run, reproduce; exit codes; one-line errors, no tracebacks."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from exo_pin import metrics as M
from exo_pin import sim
from exo_pin.cli import main

PAPER_FIGURES = [
    "fig5_set1_lsp.png",
    "fig6_set1_dsp.png",
    "fig7_set2_lsp.png",
    "fig8_set2_dsp.png",
    "fig9_set3_lsp.png",
    "fig10_set3_dsp.png",
    "fig11_set4_lsp.png",
    "fig12_set4_dsp.png",
    "fig9_set3_20kg_lsp.png",
    "fig10_set3_20kg_dsp.png",
]
PNG = b"\x89PNG\r\n\x1a\n"
REPO = Path(__file__).resolve().parents[1]


def _cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """exo-pin in a fresh interpreter (the venv's python)."""
    return subprocess.run(
        [sys.executable, "-m", "exo_pin.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got:\n{stderr}"
    assert "Traceback" not in stderr
    return lines[0]


# ----------------------------------------------------------------------------- list, help
def test_list_prints_one_line_per_scenario(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == sorted(
        [f"set{k}_{p}" for k in (1, 2, 3, 4) for p in ("lsp", "dsp")] + ["set3_20kg_lsp", "set3_20kg_dsp"]
    )
    by_name = dict(zip(names, lines, strict=True))
    assert "DSP" in by_name["set1_dsp"] and "C1, C2" in by_name["set1_dsp"]
    assert "FARC+C1, FARC+C2" in by_name["set4_lsp"] and "damping" in by_name["set4_lsp"]
    assert all("8 s" in line for line in lines)


def test_list_flags_an_invalid_file(tmp_path, capsys):
    (tmp_path / "broken.toml").write_text('description = "x"\nphase = "LSP"\n')
    assert main(["list", "--dir", str(tmp_path)]) == 2
    out = capsys.readouterr().out
    assert out.startswith("broken  INVALID: ") and "task: missing key" in out


@pytest.mark.parametrize(
    "command", [[], ["info"], ["list"], ["run"], ["reproduce"], ["sweep"], ["walk"], ["view"]]
)
def test_help_on_every_command(command, capsys):
    assert main([*command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: exo-pin") and "--help" in out


# ----------------------------------------------------------------------------- run
def test_run_writes_logs_metrics_and_the_figure(tmp_path, capsys):
    """`run set2_lsp --set duration_s=0.05`: one log per controller, metrics.json (M2 per
    controller, with wall time and interface) and the Fig. 7 equivalent."""
    out = tmp_path / "out"
    assert main(["run", "set2_lsp", "--set", "duration_s=0.05", "--out", str(out), "--no-progress"]) == 0
    for name in ("log_FARC_C1.npz", "log_FARC_C2.npz", "metrics.json", "fig7_set2_lsp.png"):
        assert (out / name).is_file(), name
    assert (out / "fig7_set2_lsp.png").read_bytes()[:8] == PNG
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["meta"]["duration_s"] == 0.05 and doc["meta"]["steady_from_s"] == pytest.approx(0.025)
    assert doc["meta"]["scenario"]["name"] == "set2_lsp" and "gains" in doc["meta"]
    assert set(doc["runs"]) == {"FARC+C1", "FARC+C2"}
    for run in doc["runs"].values():
        assert set(run["force_rms"]) == {"back", "r_cuff"} and len(run["force_rms"]["back"]) == 3
        assert len(run["tracking_rms_rad"]) == 6 and "error" not in run
        assert run["wall_time_s"] > 0 and run["interface"]["stiffness_translational_N_per_m"] == 1e4
        assert all(np.isfinite(run["chatter"]["back"]))
    log = sim.SimulationLog.load_npz(out / "log_FARC_C2.npz")
    assert log.n == 50 and "delta1n" in log and log.meta["scenario"] == "set2_lsp"
    assert "smallest knee flexion 17.2 deg" in capsys.readouterr().err


def test_run_one_controller_of_a_tracking_scenario(tmp_path):
    out = tmp_path / "t"
    args = [
        "run",
        "set1_dsp",
        "--controller",
        "C2",
        "--set",
        "duration_s=0.03",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc["runs"]) == {"C2"}
    assert set(doc["runs"]["C2"]) >= {"tracking_rms_rad", "tracking_max_rad", "u_rms_V"}
    assert (out / "log_C2.npz").is_file() and (out / "fig6_set1_dsp.png").is_file()
    assert not (out / "log_C1.npz").exists()


def test_a_failed_run_exits_1_and_the_other_still_completes(tmp_path, monkeypatch, capsys):
    """FARC+C1 stops with a pressure fault after 20 ms: exit 1, its error on one line, its
    partial log and an "error" entry in metrics.json; FARC+C2 is run and written as usual."""
    real = sim.simulate

    def simulate(plant, controller, x0, options, **kw):
        if controller.name != "FARC+C1":
            return real(plant, controller, x0, options, **kw)
        res = real(plant, controller, x0, dataclasses.replace(options, duration=0.02), **kw)
        raise sim.PressureOutOfRangeError("chamber pressure out of range at t=0.0200 s (test)", 0.02, res.log)

    monkeypatch.setattr(sim, "simulate", simulate)
    out = tmp_path / "f"
    rc = main(["run", "set2_dsp", "--set", "duration_s=0.04", "--out", str(out), "--no-progress"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "exo-pin: run set2_dsp FARC+C1 failed: chamber pressure out of range at t=0.0200 s (test)" in err
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["runs"]["FARC+C1"]["error"].startswith("chamber pressure out of range")
    assert doc["runs"]["FARC+C1"]["failed_at_s"] == 0.02
    assert "error" not in doc["runs"]["FARC+C2"]
    assert sim.SimulationLog.load_npz(out / "log_FARC_C1.npz").n == 20
    assert (out / "log_FARC_C2.npz").is_file() and (out / "fig8_set2_dsp.png").is_file()


# ----------------------------------------------------------------------------- bad input
def test_bad_scenario_file_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    text = (Path(__file__).parents[1] / "scenarios" / "set2_lsp.toml").read_text()
    bad.write_text(text.replace("duration_s = 8.0", "duration_s = -8.0"))
    proc = _cli("run", str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr)
    assert line == f"exo-pin: error: {bad}: duration_s: expected a number of seconds > 0, got -8.0 (number)"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["run", "set2_lsp", "--set", "interface.stifness=3"], "(--set interface.stifness=3): interface.stifness: unknown key"),
        (["run", "set2_lsp", "--set", "duration_s"], "set2_lsp.toml: --set 'duration_s': expected KEY=VALUE"),
        (["run", "set1_lsp", "--controller", "FARC+C2"], "error: --controller FARC+C2: expected controller names for task 'tracking'"),
        (["run", "set9"], "unknown scenario 'set9'; expected one of: set1_dsp"),
        (["run", "nowhere/x.toml"], "scenario file not found: nowhere/x.toml"),
        (["reproduce", "--jobs", "0"], "argument --jobs: expected a whole number in 1..256, got '0'"),
        (["run"], "the following arguments are required: SCENARIO"),
        (["view"], "the following arguments are required: LOG.npz"),
        (["view", "nowhere/log.npz"], "log not found: nowhere/log.npz"),
        (["view", str(REPO / "pyproject.toml")], "pyproject.toml: not a log.npz of a simulation run"),
        (["view", "log.npz", "--fps", "0"], "argument --fps: expected a positive number, got '0'"),
        (["view", "nowhere/log.npz", "--html", str(REPO / "tests")], "is a folder; expected a file name"),
    ],
)  # fmt: skip
def test_user_mistakes_exit_2_without_traceback(args, needle):
    proc = _cli(*args)
    assert proc.returncode == 2, proc.stderr
    line = _one_error_line(proc.stderr)
    assert line.startswith("exo-pin") and "error: " in line and needle in line, line


# ----------------------------------------------------------------------------- reproduce
@pytest.mark.slow
def test_reproduce_quick_end_to_end(tmp_path):
    """`reproduce --quick --jobs 2`: metrics.json of the documented shape (with the half-period
    runs and the claims' verdicts), the ten figures and report.md with the claims. Runs that
    fail (exit 1) are listed with their error."""
    out = tmp_path / "rq"
    proc = _cli("reproduce", "--quick", "--jobs", "2", "--out", str(out), "--no-progress", timeout=900)
    assert proc.returncode in (0, 1), proc.stderr
    assert "Traceback" not in proc.stderr
    doc = json.loads((out / "metrics.json").read_text())
    M.validate_reproduce_metrics(doc)
    assert doc["meta"]["duration_s"] == 1.0 and doc["meta"]["steady_from_s"] == 0.5 and doc["meta"]["quick"]
    failed = [
        f"{k} {p} {c}" for k in ("set1", "set2", "set3", "set4", "set3_20kg") for p in ("LSP", "DSP")
        for c, run in doc[k][p].items() if "error" in run
    ]  # fmt: skip
    assert (proc.returncode == 1) == bool(failed)
    for entry in failed:
        k, p, c = entry.split()
        assert f"exo-pin: run {k}_{p.lower()} {c} failed: " in proc.stderr
    for name in PAPER_FIGURES:
        assert (out / name).read_bytes()[:8] == PNG, name
    report = (out / "report.md").read_text()
    assert "## The paper's claims" in report
    for key in ("(a)", "(b)", "(c)", "(c_paper_load)", "(d)"):
        assert report.count(f"| {key} ") == 2  # one row per phase
    for key in ("a", "b", "c", "d"):
        for p in ("LSP", "DSP"):
            c = doc["claims"][key][p]
            assert c["verdict"] in ("holds", "fails", "inconclusive")
            if c["verdict"] != "inconclusive":
                assert abs(c["effect"]) >= 3 * c["noise"], (key, p, c)
    assert len(list((out / "logs").glob("*.npz"))) == 40  # 20 runs, each also at half the period


def test_a_signal_inside_a_compiled_call_during_set_up_exits_like_the_signal(monkeypatch, capsys):
    """A SIGTERM that lands in a numba call outside the simulator (building a run) reaches the
    CLI as a SystemError chained to the TerminationSignal: exit 143 and one line, no
    traceback; a SystemError without an interrupt behind it is not swallowed."""
    import signal

    from exo_pin import cli
    from exo_pin.exceptions import TerminationSignal

    def interrupted(args):
        try:
            raise TerminationSignal(signal.SIGTERM)
        except TerminationSignal as stop:
            raise SystemError("CPUDispatcher returned a result with an exception set") from stop

    monkeypatch.setattr(cli, "_cmd_info", interrupted)
    assert cli.main(["info"]) == 143
    assert capsys.readouterr().err.strip() == "exo-pin: interrupted by SIGTERM"

    def broken(args):
        raise SystemError("not an interrupt")

    monkeypatch.setattr(cli, "_cmd_info", broken)
    with pytest.raises(SystemError, match="not an interrupt"):
        cli.main(["info"])
