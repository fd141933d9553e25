"""Parameter sweeps (exo_pin.sweep, ``exo-pin sweep``): spec validation, the runner shared with
``reproduce`` (exo_pin.sweep.runner), the local and dask backends, failing runs as rows, resume,
exit codes, and run-to-run determinism."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from spec_files import read_rows, write_spec

import exo_pin.exceptions
from exo_pin import sweep as S
from exo_pin.cli import main
from exo_pin.experiments import run_controller
from exo_pin.scenarios import find_scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]

PNG = b"\x89PNG\r\n\x1a\n"
# Damping of 1e5 N s/m in the plant's interface: a chamber-pressure fault within 1 ms (both FARC
# controllers), so the failing runs cost nothing.
FAILING_DAMPING = 1e5
SWEEP8 = f"""
scenario = "set2_lsp"
mode = "grid"
[fixed]
duration_s = 0.05
[parameters]
"interface.damping_translational_Ns_per_m" = [0.0, 10.0, 50.0, {FAILING_DAMPING!r}]
"""


_write, _rows = write_spec, read_rows


def _physics(row: dict[str, str]) -> dict[str, str]:
    return {k: v for k, v in row.items() if k not in S.TIMING_COLUMNS}


# ----------------------------------------------------------------------------- validation
BAD_SPECS = [
    ('scenario = "set2_lsp"\nfoo = 1\n[parameters]\nduration_s = [0.1]\n', "foo", "unknown key"),
    (
        'scenario = "set2_lsp"\n[parameters]\n"hydraulics.bulk_modulus_Pa" = [1e9]\n',
        "parameters.hydraulics.bulk_modulus_Pa",
        "unknown or unsupported key",
    ),
    (
        'scenario = "set2_lsp"\n[parameters]\n"controller.kp" = [1.0]\n',
        "parameters.controller.kp",
        "unknown or unsupported key",
    ),
    ('scenario = "set2_lsp"\n[parameters]\nphase = ["LSP", "DSP"]\n', "parameters.phase", "unsupported"),
    (
        'scenario = "set2_lsp"\n[parameters]\n"payload.mass_kg" = ["heavy"]\n',
        "parameters.payload.mass_kg",
        "expected a finite number, got 'heavy'",
    ),
    ('scenario = "set2_lsp"\n[parameters]\nduration_s = 0.1\n', "parameters.duration_s", "non-empty list"),
    ('scenario = "set2_lsp"\n[parameters]\nduration_s = []\n', "parameters.duration_s", "empty list"),
    ('scenario = "set2_lsp"\n[parameters]\n', "parameters", "non-empty table"),
    (
        'scenario = "set2_lsp"\nmode = "random"\nsamples = 4\n[parameters]\n'
        '"payload.mass_kg" = { low = 3.0, high = 1.0 }\n',
        "parameters.payload.mass_kg",
        "low <= high",
    ),
    (
        'scenario = "set2_lsp"\nmode = "random"\nsamples = 4\n[parameters]\n'
        '"payload.mass_kg" = { low = 0.0, high = 1.0, log = true }\n',
        "parameters.payload.mass_kg",
        "low > 0",
    ),
    (
        'scenario = "set2_lsp"\nmode = "random"\n[parameters]\n"payload.mass_kg" = { low = 0.0, high = 1.0 }\n',
        "samples",
        "missing key",
    ),
    (
        'scenario = "set2_lsp"\nmode = "random"\nsamples = 2\n[parameters]\n"payload.mass_kg" = [1.0]\n',
        "parameters.payload.mass_kg",
        "random mode",
    ),
    ('scenario = "set2_lsp"\nmode = "sobol"\n[parameters]\nduration_s = [0.1]\n', "mode", "grid, random"),
    ('scenario = "set9_xyz"\n[parameters]\nduration_s = [0.1]\n', "scenario", "unknown scenario 'set9_xyz'"),
    ('scenario = "nowhere/x.toml"\n[parameters]\nduration_s = [0.1]\n', "scenario", "not found"),
    (
        'scenario = "set2_lsp"\ncontrollers = ["C1"]\n[parameters]\nduration_s = [0.1]\n',
        "controllers",
        "FARC+C1",
    ),
    ('scenario = "set2_lsp"\n[parameters]\nlog_every = [1]\n', "parameters.log_every", ">= 10"),
    ('scenario = "set2_lsp"\n[parameters]\nduration_s = [0.1]\n[fixed]\nduration_s = 0.2\n', "", "[fixed]"),
]
# Values the scenario itself rejects: found when every run's scenario is built up front.
BAD_POINTS = [
    (
        'scenario = "set2_lsp"\n[parameters]\n"interface.damping_translational_Ns_per_m" = [0.0, -1.0]\n',
        "parameters.interface.damping_translational_Ns_per_m",
        ">= 0",
    ),
    (
        'scenario = "set1_lsp"\n[parameters]\n"interface.damping_translational_Ns_per_m" = [1.0]\n',
        "parameters.interface",
        "tracking scenario",
    ),
    ('scenario = "set2_lsp"\n[parameters]\nduration_s = [0.1, 0.0]\n', "parameters.duration_s", "> 0"),
    ('scenario = "set2_lsp"\n[parameters]\n"payload.body" = ["tail"]\n', "payload", "missing key"),
]


@pytest.mark.parametrize(("text", "key", "problem"), BAD_SPECS + BAD_POINTS)
def test_bad_specs_raise_one_line_errors_naming_file_and_key(tmp_path, text, key, problem):
    path = _write(tmp_path, text)
    with pytest.raises(S.SweepError) as info:
        S.plan_runs(S.load_sweep(path))
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    assert key in msg and problem in msg, msg
    assert isinstance(info.value, ValueError)


def test_missing_spec_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        S.load_sweep(tmp_path / "nope.toml")


def test_every_supported_key_is_a_scenario_override_key():
    s = load_scenario(find_scenario("set2_lsp"))
    for key in S.SUPPORTED_KEYS:
        assert key.split(".")[0] in s.to_toml_dict() or key.split(".")[0] in (
            "payload",
            "model",
            "contact",
            "gains",
            "steady_from_s",
        )
    assert "payload.mass_kg" in S.SUPPORTED_KEYS and "duration_s" in S.SUPPORTED_KEYS
    assert "controllers" not in S.SUPPORTED_KEYS


# ----------------------------------------------------------------------------- planning
def test_grid_plan_ids_and_nested_tables(tmp_path):
    quoted = _write(tmp_path, SWEEP8, "a.toml")
    nested = _write(
        tmp_path,
        'scenario = "set2_lsp"\n[fixed]\nduration_s = 0.05\n[parameters.interface]\n'
        f"damping_translational_Ns_per_m = [0.0, 10.0, 50.0, {FAILING_DAMPING!r}]\n",
        "b.toml",
    )
    runs = S.plan_runs(S.load_sweep(quoted))
    assert len(runs) == 8
    assert [r.run_id for r in runs] == [r.run_id for r in S.plan_runs(S.load_sweep(nested))]
    assert len({r.run_id for r in runs}) == 8
    assert [r.controller for r in runs[:2]] == ["FARC+C1", "FARC+C2"]
    assert runs[-1].scenario.interface.damping_translational_Ns_per_m == FAILING_DAMPING
    assert all(r.scenario.duration_s == 0.05 for r in runs)
    # the id depends on the fixed values too (a resumed sweep with another duration reruns)
    longer = S.plan_runs(S.load_sweep(_write(tmp_path, SWEEP8.replace("0.05", "0.06"), "c.toml")))
    assert longer[0].params == runs[0].params and longer[0].run_id != runs[0].run_id


def test_payload_mass_zero_means_no_payload(tmp_path):
    path = _write(tmp_path, 'scenario = "set3_lsp"\n[parameters]\n"payload.mass_kg" = [0.0, 1.5]\n')
    runs = S.plan_runs(S.load_sweep(path))
    assert runs[0].scenario.payload is None
    assert runs[-1].scenario.payload.mass_kg == 1.5


def test_random_plan_is_seeded_and_in_range(tmp_path):
    text = (
        'scenario = "set2_lsp"\nmode = "random"\nsamples = 5\nseed = 3\ncontrollers = ["FARC+C2"]\n'
        '[parameters]\n"payload.mass_kg" = { low = 0.5, high = 3.0 }\n'
        '"interface.stiffness_translational_N_per_m" = { low = 1e2, high = 1e4, log = true }\n'
    )
    a = S.plan_runs(S.load_sweep(_write(tmp_path, text, "a.toml")))
    b = S.plan_runs(S.load_sweep(_write(tmp_path, text, "b.toml")))
    c = S.plan_runs(S.load_sweep(_write(tmp_path, text.replace("seed = 3", "seed = 4"), "c.toml")))
    assert len(a) == 5 and [r.params for r in a] == [r.params for r in b]
    assert [r.params for r in a] != [r.params for r in c]
    for r in a:
        assert 0.5 <= r.params["payload.mass_kg"] <= 3.0
        assert 1e2 <= r.params["interface.stiffness_translational_N_per_m"] <= 1e4


# ----------------------------------------------------------------------------- determinism
def test_same_scenario_twice_gives_identical_metrics():
    s = load_scenario(find_scenario("set2_lsp"), ["duration_s=0.08"])
    a = run_controller(s, "FARC+C1")
    b = run_controller(s, "FARC+C1")
    assert not a.failed and not b.failed
    fa, fb = S.flatten_metrics(s.task, a.metrics), S.flatten_metrics(s.task, b.metrics)
    assert fa.keys() == fb.keys()
    for k in fa:
        assert fa[k] == fb[k] or (math.isnan(fa[k]) and math.isnan(fb[k])), k
    assert a.simulated_s == b.simulated_s and a.error == b.error


# ----------------------------------------------------------------------------- the runner
def test_runner_hands_every_result_once_on_each_backend():
    """run_tasks (shared by reproduce and sweep): each task's result reaches on_result exactly
    once, in this process and on a two-worker pool, and the bar counts them."""
    from exo_pin.sweep.runner import RunProgress, run_tasks

    class Counting(RunProgress):
        advanced = 0

        def advance(self):
            self.advanced += 1

    tasks = [-3, -1, 2, -5, 4]
    for backend in ("inline", "local"):
        got: list[int] = []
        bar = Counting("test", len(tasks), enabled=False)
        run_tasks(abs, tasks, on_result=got.append, on_lost=None, backend=backend, workers=2, progress=bar)
        assert sorted(got) == [1, 2, 3, 4, 5], backend
        assert bar.advanced == len(tasks), backend
        bar.close()
    with pytest.raises(ValueError, match="backend: expected one of inline, local, dask, got 'spark'"):
        run_tasks(abs, tasks, on_result=print, on_lost=None, backend="spark")


def test_runner_records_a_lost_worker_on_one_line():
    """A task that kills its worker every time (here: it exits) is run 1 + retries times, then
    it is on_lost's record, with the error on one line; the runner itself does not raise."""
    import os

    from exo_pin.sweep.runner import run_tasks

    got: list[tuple[int, str]] = []
    run_tasks(os._exit, [3], on_result=got.append, on_lost=lambda task, error: (task, error), workers=1)
    assert len(got) == 1 and got[0][0] == 3
    assert got[0][1].startswith("worker failed: its worker died 3 times (BrokenProcessPool: "), got[0][1]
    assert "\n" not in got[0][1]


def test_lost_run_row_is_a_lost_row_with_empty_metrics(tmp_path):
    """A sweep run whose worker is lost is a row: status lost (a resumed sweep runs it again),
    the error, failed at 0 s, every metric column empty (NaN), no worker or set-up time."""
    from exo_pin.sweep.rows import lost_run_row

    spec = S.load_sweep(_write(tmp_path, SWEEP8))
    run = S.plan_runs(spec)[0]
    row = lost_run_row(run, "worker failed: KilledWorker: gone")
    assert row["run_id"] == run.run_id and row["controller"] == run.controller
    assert row["status"] == "lost" and row["error"] == "worker failed: KilledWorker: gone"
    assert row["failed_at_s"] == "0.0" and row["simulated_s"] == "0.0" and row["wall_time_s"] == "0.0"
    assert "worker" not in row and "setup_time_s" not in row
    columns = S.metric_columns(spec.scenario.task, spec.scenario.phase)
    assert set(columns) <= set(row) and all(row[c] == "" for c in columns)


# ----------------------------------------------------------------------------- running
def _check_sweep8(result: S.SweepResult, out: Path) -> list[dict[str, str]]:
    rows = _rows(out / "results.csv")
    assert len(rows) == 8
    assert [r["run_id"] for r in rows] == [r.run_id for r in result.runs]
    failed = [r for r in rows if r["status"] == "failed"]
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 6 and len(failed) == 2
    for r in failed:
        assert float(r["interface.damping_translational_Ns_per_m"]) == FAILING_DAMPING
        assert "chamber pressure" in r["error"]
        assert 0.0 <= float(r["failed_at_s"]) < 0.01
    for r in ok:
        assert r["error"] == "" and float(r["simulated_s"]) > 0.04
        assert float(r["force_rms_mean_N"]) > 0.0 and float(r["wall_time_s"]) > 0.0
    assert result.failed and set(result.failed_ids) == {r["run_id"] for r in failed}
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["summary"]["state"] == "done"
    assert doc["summary"]["ok"] == 6 and doc["summary"]["failed"] == 2
    assert doc["spec"]["parameters"]["interface.damping_translational_Ns_per_m"][-1] == FAILING_DAMPING
    assert (out / "summary.png").read_bytes().startswith(PNG)
    return rows


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    spec = _write(tmp, SWEEP8)
    out = tmp / "out"
    result = S.run_sweep(spec, out, backend="local", workers=2, progress=False, echo=lambda _m: None)
    return spec, out, result


def test_local_backend_two_workers_with_a_failing_run(local_sweep):
    _spec, out, result = local_sweep
    rows = _check_sweep8(result, out)
    assert len(result.ran) == 8 and not result.skipped
    assert len({r["worker"] for r in rows}) == 2  # both workers did some


needs_dask = pytest.mark.skipif(
    importlib.util.find_spec("distributed") is None,
    reason="dask.distributed is not installed (pip install -e .[dask]; scripts/test.sh installs it)",
)


def test_dask_backend_without_the_extra_is_a_clear_error(monkeypatch, tmp_path):
    """--backend dask without dask.distributed installed: exit 2, one line naming the extra,
    nothing written."""
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "distributed" else real(name, *a)
    )
    out = tmp_path / "out"
    with pytest.raises(exo_pin.exceptions.MissingDependencyError, match=r"pip install 'exo_pin\[dask\]'"):
        S.run_sweep(ROOT / "sweeps" / "example.toml", out, backend="dask", progress=False)
    assert main(["sweep", str(ROOT / "sweeps" / "example.toml"), "--backend", "dask", "--out", str(out)]) == 2
    assert not out.exists()


@needs_dask
def test_dask_backend_local_cluster_two_workers(local_sweep, tmp_path):
    spec, _out, local = local_sweep
    out = tmp_path / "out"
    result = S.run_sweep(spec, out, backend="dask", workers=2, progress=False, echo=lambda _m: None)
    rows = _check_sweep8(result, out)
    # the same runs give the same physics on either backend
    assert [_physics(r) for r in rows] == [_physics(r) for r in _rows(local.results_path)]


def test_resume_runs_only_the_missing_runs(local_sweep, tmp_path):
    spec, out, _ = local_sweep
    work = tmp_path / "resume"
    work.mkdir()
    original = (out / "results.csv").read_text()
    (work / "results.csv").write_text(original)
    rows = _rows(work / "results.csv")
    dropped = {rows[1]["run_id"], rows[4]["run_id"]}
    kept = [r for r in rows if r["run_id"] not in dropped]
    with (work / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(kept)
    result = S.run_sweep(spec, work, workers=1, progress=False, echo=lambda _m: None)
    assert set(result.ran) == dropped and len(result.skipped) == 6
    new = _rows(work / "results.csv")
    assert [r["run_id"] for r in new] == [r["run_id"] for r in rows]
    by_id = {r["run_id"]: r for r in new}
    for r in kept:  # untouched, wall time included
        assert by_id[r["run_id"]] == r
    for r in rows:
        assert _physics(by_id[r["run_id"]]) == _physics(r)
    doc = json.loads((work / "sweep.json").read_text())
    assert doc["summary"]["ran_now"] == 2 and doc["summary"]["skipped_from_earlier"] == 6


def test_cli_exit_codes(local_sweep, tmp_path, capsys):
    spec, out, _ = local_sweep
    # everything already done, two runs failed: exit 1, nothing reruns
    before = (out / "results.csv").read_text()
    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 1
    assert (out / "results.csv").read_text() == before
    assert "8 from before, 2 failed" in capsys.readouterr().out
    # all ok: exit 0
    ok_spec = _write(
        tmp_path,
        'scenario = "set2_lsp"\ncontrollers = ["FARC+C2"]\n[parameters]\nduration_s = [0.05]\n',
        "ok.toml",
    )
    assert (
        main(["sweep", str(ok_spec), "--out", str(tmp_path / "ok"), "--workers", "1", "--no-progress"]) == 0
    )
    assert [r["status"] for r in _rows(tmp_path / "ok" / "results.csv")] == ["ok"]
    # bad input: exit 2, one line, no traceback, nothing written
    bad = _write(tmp_path, 'scenario = "set2_lsp"\n[parameters]\n"hydraulics.beta_Pa" = [1e9]\n', "bad.toml")
    proc = subprocess.run(
        [sys.executable, "-m", "exo_pin.cli", "sweep", str(bad), "--out", str(tmp_path / "bad")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr
    assert (
        lines[0].startswith("exo-pin: error: ") and "hydraulics.beta_Pa" in lines[0] and str(bad) in lines[0]
    )
    assert not (tmp_path / "bad").exists()
    # option errors: exit 2
    assert main(["sweep", str(ok_spec), "--scheduler", "tcp://127.0.0.1:1", "--no-progress"]) == 2
    assert "--scheduler" in capsys.readouterr().err
    assert main(["sweep", str(ok_spec), "--backend", "spark"]) == 2
    assert main(["sweep", str(ok_spec), "--workers", "0"]) == 2


@needs_dask
def test_existing_dask_scheduler(tmp_path):
    from distributed import LocalCluster

    spec = _write(
        tmp_path,
        'scenario = "set2_lsp"\ncontrollers = ["FARC+C2"]\n[parameters]\n'
        f'"interface.damping_translational_Ns_per_m" = [0.0, {FAILING_DAMPING!r}]\nduration_s = [0.05]\n',
    )
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        result = S.run_sweep(
            spec,
            tmp_path / "out",
            backend="dask",
            scheduler=cluster.scheduler_address,
            progress=False,
            echo=lambda _m: None,
        )
        assert cluster.scheduler_address  # still up: the sweep does not close a cluster it did not start
    assert [r["status"] for r in _rows(tmp_path / "out" / "results.csv")] == ["ok", "failed"]
    assert result.failed


def test_killed_sweep_loses_nothing_done(tmp_path):
    import os
    import signal
    import time

    spec = _write(
        tmp_path,
        'scenario = "set2_lsp"\ncontrollers = ["FARC+C2"]\n[parameters]\n'
        "duration_s = [0.1, 0.15, 0.2, 0.25, 0.3, 0.35]\n",
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "exo_pin.cli", "sweep", str(spec), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(
        [*cmd, "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 60.0
        done: list[dict[str, str]] = []
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "results.csv").is_file():
                done = _rows(out / "results.csv")
                if len(done) >= 2:
                    break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    done = _rows(out / "results.csv")
    assert 1 <= len(done) < 6 and all(r["status"] == "ok" for r in done)  # killed midway
    result = S.run_sweep(spec, out, workers=1, progress=False, echo=lambda _m: None)
    after = {r["run_id"]: r for r in _rows(out / "results.csv")}
    assert len(after) == 6 and all(r["status"] == "ok" for r in after.values())
    assert len(result.ran) == 6 - len(done) and set(result.skipped) == {r["run_id"] for r in done}
    for r in done:
        assert after[r["run_id"]] == r
