"""Issue 18, every finding rerun as written: the CLI in a subprocess, real signals, a real
dask LocalCluster, real resource limits. Each test's docstring names the finding and the
documented behaviour (docs/reliability.md has the table)."""

from __future__ import annotations

import csv
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from processes import alive, descendants

from exo_pin import sim
from exo_pin.resources import default_urdf_path, scenarios_dir

PY = sys.executable
SHORT = 'scenario = "set2_lsp"\ncontrollers = ["FARC+C2"]\n[parameters]\nduration_s = [{}]\n'


def _cli(*args: str, timeout: float = 60.0, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "exo_pin.cli", *args], capture_output=True, text=True, timeout=timeout, **kw
    )


class Command:
    """An exo-pin command running in the background in its own session, its stdout and stderr
    going to files (so they can be read while it runs)."""

    def __init__(self, tmp: Path, *args: str):
        tmp.mkdir(parents=True, exist_ok=True)
        self.out_path, self.err_path = (
            tmp / f"stdout-{time.monotonic_ns()}",
            tmp / f"stderr-{time.monotonic_ns()}",
        )
        with self.out_path.open("w") as out, self.err_path.open("w") as err:
            self.proc = subprocess.Popen(
                [PY, "-m", "exo_pin.cli", *args], stdout=out, stderr=err, start_new_session=True
            )
        self.pid = self.proc.pid

    @property
    def stdout(self) -> str:
        return self.out_path.read_text()

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def poll(self):
        return self.proc.poll()

    def stop(self) -> None:
        """Kill the whole session if it still runs (a failed test leaves nothing behind)."""
        if self.proc.poll() is None:
            os.killpg(self.pid, signal.SIGKILL)
            self.proc.wait(timeout=30)


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got:\n{stderr}"
    assert "Traceback" not in stderr
    return lines[0]


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def _wait_for(predicate, timeout: float, cmd: Command | None = None, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        if cmd is not None and cmd.poll() is not None:
            raise AssertionError(f"the command ended (rc {cmd.poll()}) before {what}:\n{cmd.stderr}")
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# ----------------------------------------------------------------------------- bad input
BAD_INPUT = [
    ("log_every beyond the run", ["run", "set2_lsp", "--set", "log_every=1000000"], "(--set log_every=1000000): log_every: expected an integer <= 20000"),
    ("duration 1e9 (TiB)", ["run", "set2_lsp", "--set", "duration_s=1e9"], "(--set duration_s=1e9): duration_s: expected a run within exo_pin's limits"),
    ("duration 1e308 (overflow)", ["run", "set2_lsp", "--set", "duration_s=1e308"], "inf plant steps"),
    ("dt 5e-324 (zero division)", ["run", "set2_lsp", "--set", "dt_s=5e-324"], "dt_s: expected a number of seconds >= 1e-07, got 5e-324"),
    ("walk of 1e6 steps", ["walk", "--steps", "1000000"], "--steps 1000000: a walk of 1.091e+06 s simulated"),
    ("walk at 0.001 steps/min", ["walk", "--cadence", "0.001"], "--steps 6 --cadence 0.001: a walk of"),
    ("walk at 1e6 steps/min", ["walk", "--cadence", "1e6"], "argument --cadence: expected steps per minute in (0, 240], got '1e6'"),
    ("scheduler not an address", ["sweep", "SPEC", "--backend", "dask", "--scheduler", "not-an-address"], "--scheduler 'not-an-address': expected a dask scheduler address"),
    ("scheduler http", ["sweep", "SPEC", "--backend", "dask", "--scheduler", "http://127.0.0.1:1"], "unknown address scheme 'http'"),
    ("walk --out a file", ["walk", "--out", "FILE"], "--out 'FILE': is a file; expected a folder"),
    ("walk --out ''", ["walk", "--out", ""], "--out '': expected a folder name"),
    ("run --out ''", ["run", "set2_lsp", "--out", ""], "--out '': expected a folder name"),
    ("a folder as scenario", ["run", "DIR"], "scenario is a folder, not a file: DIR"),
    ("a folder as spec", ["sweep", "DIR"], "sweep spec is a folder, not a file: DIR"),
    ("a folder as URDF", ["info", "--urdf", "DIR"], "URDF file is a folder, not a file: DIR"),
    ("--controller FOO", ["run", "set2_lsp", "--controller", "FOO"], "error: --controller FOO: expected controller names for task 'interaction'"),
    ("--workers 1e6", ["sweep", "SPEC", "--workers", "1000000"], "argument --workers: expected a whole number in 1..256"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "argv", "needle"), BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_is_one_line_exit_2_within_20_s(tmp_path, case, argv, needle):
    """Issue 18, "Tracebacks or hangs for bad input": each is one line, exit 2, in under 20 s,
    naming what was typed; nothing is simulated or written."""
    spec = tmp_path / "spec.toml"
    spec.write_text(SHORT.format("0.02"))
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_dir").mkdir()
    subs = {"SPEC": str(spec), "FILE": str(tmp_path / "a_file"), "DIR": str(tmp_path / "a_dir")}
    argv = [subs.get(a, a) for a in argv]
    needle = needle.replace("FILE", subs["FILE"]).replace("DIR", subs["DIR"])
    t0 = time.monotonic()
    proc = _cli(*argv, *(["--no-progress"] if argv[0] != "info" else []), cwd=tmp_path)
    assert time.monotonic() - t0 < 20.0
    assert proc.returncode == 2, proc.stderr
    line = _one_error_line(proc.stderr)
    assert needle in line, line
    assert not (tmp_path / "out").exists()


def test_huge_sweeps_are_refused_before_planning(tmp_path):
    """Issue 18: a random sweep of 1e8 samples (13.9 GB planning before) and a 1000 x 1000 grid
    (hung silently) are counted before planning and refused on one line, in a fraction of a
    second of planning; --max-runs lets a larger sweep through up to 1e6 runs."""
    rand = tmp_path / "rand.toml"
    rand.write_text(
        'scenario = "set2_lsp"\nmode = "random"\nsamples = 100000000\n[parameters]\n'
        '"payload.mass_kg" = { low = 0.5, high = 3.0 }\n'
    )
    values = ", ".join(str(0.02 + k * 1e-5) for k in range(1000))
    grid = tmp_path / "grid.toml"
    grid.write_text(
        f'scenario = "set2_lsp"\n[parameters]\nduration_s = [{values}]\n"payload.mass_kg" = [{values}]\n'
    )
    mid = tmp_path / "mid.toml"
    mid.write_text(f'scenario = "set2_lsp"\ncontrollers = ["FARC+C2"]\n[parameters]\nduration_s = [{values}]\n'
                   '"payload.mass_kg" = [' + ", ".join(str(1.0 + k) for k in range(11)) + "]\n")  # fmt: skip
    for path, needle in (
        (
            rand,
            "samples: 100000000 samples x 2 controller(s) = 200000000 runs, over exo_pin's limit of 1000000",
        ),
        (grid, "parameters: a grid of 1000 x 1000 points x 2 controller(s) = 2000000 runs"),
        (mid, "= 11000 runs, over the limit of 10000; pass --max-runs 11000 to run them all"),
    ):
        t0 = time.monotonic()
        proc = _cli("sweep", str(path), "--out", str(tmp_path / "o"), "--no-progress")
        assert time.monotonic() - t0 < 20.0
        assert proc.returncode == 2 and needle in _one_error_line(proc.stderr), proc.stderr
    proc = _cli("sweep", str(mid), "--max-runs", "11000", "--dry-run", "--out", str(tmp_path / "o"))
    assert proc.returncode == 0 and "11000 runs, 0 already in" in proc.stdout, proc.stderr


def test_a_bom_is_accepted_and_dry_run_checks_without_simulating(tmp_path):
    """Issue 18: a UTF-8 byte-order mark gave "Invalid statement"; it is valid UTF-8 text, so
    scenario and sweep files with one load. --dry-run checks everything and runs nothing."""
    scen = tmp_path / "bom.toml"
    scen.write_bytes(b"\xef\xbb\xbf" + (scenarios_dir() / "set2_lsp.toml").read_bytes())
    spec = tmp_path / "bomspec.toml"
    spec.write_bytes(b"\xef\xbb\xbf" + SHORT.format("0.02").encode())
    proc = _cli("run", str(scen), "--dry-run", "--out", str(tmp_path / "r"))
    assert proc.returncode == 0 and "bom: would run FARC+C1, FARC+C2" in proc.stdout, proc.stderr
    proc = _cli("sweep", str(spec), "--dry-run", "--out", str(tmp_path / "s"))
    assert proc.returncode == 0 and "1 runs, 0 already in" in proc.stdout, proc.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "s").exists()


# ----------------------------------------------------------------------------- URDF
def _urdf(tmp_path: Path, old: str, new: str, name: str = "bad.urdf") -> Path:
    text = default_urdf_path().read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


URDF_CASES = [
    ('<mass value="3"/>', '<mass value="nan"/>', "link l_shank inertial mass", "expected a finite number > 0 [kg], got 'nan'"),
    ('<mass value="3"/>', '<mass value="inf"/>', "link l_shank inertial mass", "got 'inf'"),
    ('<mass value="1.5"/>', '<mass value="nan"/>', "link l_foot inertial mass", "got 'nan'"),  # the root link
    ('<mass value="3"/>', '<mass value="four"/>', "link l_shank inertial mass", "got 'four'"),
    ('izz="0.048"', 'izz="-0.048"', "link l_shank inertial inertia", "expected a positive definite tensor"),
    ('ixx="0.048"', 'ixx="0.2"', "link l_shank inertial inertia", "triangle inequality I1 + I2 >= I3"),
    ('ixx="0.048"', 'ixx="big"', "link l_shank inertial inertia ixx", "expected a finite number, got 'big'"),
    ('izz="0.048"', 'izz="nan"', "link l_shank inertial inertia izz", "got 'nan'"),
    ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 one"/>', "joint l_ankle axis xyz", "expected 3 finite numbers, got '0 0 one'"),
    ('lower="-0.7"', 'lower="low"', "joint l_ankle limit lower", "expected a finite number, got 'low'"),
    ('lower="-0.7" upper="0.6"', 'lower="0.6" upper="-0.7"', "joint l_ankle limit", "expected lower < upper"),
    ('effort="300"', 'effort="lots"', "joint l_ankle limit effort", "got 'lots'"),
    ('effort="300"', 'effort="-1"', "joint l_ankle limit effort", "expected a number >= 0"),
    ('<origin xyz="0 0.43 0"/>', '<origin xyz="0 a 0"/>', "joint l_knee origin xyz", "got '0 a 0'"),
    ('radius="0.035"', 'radius="thin"', "link l_shank visual geometry cylinder radius", "got 'thin'"),
    ('rgba="0.55 0.55 0.6 1"', 'rgba="grey"', "material unit_grey color rgba", "expected 4 finite numbers"),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "key", "problem"), URDF_CASES, ids=[c[1] for c in URDF_CASES])
def test_urdf_values_are_checked_before_pinocchio(tmp_path, capfd, old, new, key, problem):
    """Issue 18: a NaN or infinite mass loaded that link at 0 kg, a negative izz gave the mass
    matrix a negative eigenvalue, words where numbers belong gave urdfdom's C++ errors. Now
    each is a URDFFieldError naming the file, the element and the value, and nothing reaches
    file descriptor 2."""
    import exo_pin

    path = _urdf(tmp_path, old, new)
    with pytest.raises(exo_pin.exceptions.URDFFieldError) as info:
        exo_pin.ExoModel.from_urdf(path)
    err = info.value
    assert (err.source, err.key) == (str(path), key), str(err)
    assert problem in str(err) and "\n" not in str(err)
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == ""


def test_urdfdom_messages_never_reach_the_user(tmp_path):
    """An error only urdfdom finds (a robot without a name) is one ModelError line carrying
    urdfdom's message; through the CLI, stderr is exactly that line, exit 2. The packaged
    URDF still loads, mass and inertias unchanged."""
    import exo_pin

    path = _urdf(tmp_path, '<robot name="exo_sagittal">', "<robot>")
    proc = _cli("info", "--urdf", str(path))
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr)
    assert "Pinocchio could not load it" in line and "No name given for the robot" in line, line
    inf = _urdf(tmp_path, '<mass value="3"/>', '<mass value="inf"/>', "inf.urdf")
    proc = _cli("info", "--urdf", str(inf))
    assert proc.returncode == 2 and "got 'inf'" in _one_error_line(proc.stderr)
    exo = exo_pin.ExoModel.from_urdf()
    assert exo.total_mass() == pytest.approx(32.0)
    assert np.all(np.linalg.eigvalsh(exo.terms(exo.configuration(np.zeros(6)), np.zeros(9)).M) > 0)


# ----------------------------------------------------------------------------- run identity
def test_resume_reruns_an_edited_scenario_and_a_users_own_set2_lsp(tmp_path):
    """Issue 18: a resumed sweep reused the rows of an edited scenario (id from the file name).
    Now the id hashes the resolved scenario: editing the stiffness 1e4 -> 3e4 re-runs both runs,
    and a user's own set2_lsp.toml (other damping) does not collide with the packaged one; an
    unchanged file is still resumed."""
    text = (scenarios_dir() / "set2_lsp.toml").read_text()
    mine = tmp_path / "my.toml"
    mine.write_text(text)
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'scenario = "my.toml"\n[fixed]\nduration_s = 0.02\n[parameters]\n"payload.mass_kg" = [0.0]\n'
    )
    out = tmp_path / "out"
    args = ("sweep", str(spec), "--out", str(out), "--workers", "2", "--no-progress")
    first = _cli(*args, timeout=300)
    assert first.returncode == 0 and "2 ran, 0 from before" in first.stdout, first.stderr
    again = _cli(*args, timeout=300)
    assert again.returncode == 0 and "0 ran, 2 from before" in again.stdout, again.stderr
    assert "stiffness_translational_N_per_m = 1e4" in text
    mine.write_text(
        text.replace("stiffness_translational_N_per_m = 1e4", "stiffness_translational_N_per_m = 3e4")
    )
    edited = _cli(*args, timeout=300)
    assert edited.returncode == 0 and "2 ran, 0 from before" in edited.stdout, edited.stderr
    assert len(_rows(out / "results.csv")) == 4  # the old rows are kept, untouched

    from exo_pin import sweep as S

    own = tmp_path / "mine" / "set2_lsp.toml"
    own.parent.mkdir()
    own.write_text(
        text.replace("damping_translational_Ns_per_m = 0.0", "damping_translational_Ns_per_m = 5.0")
    )
    packaged = tmp_path / "pk.toml"
    packaged.write_text('scenario = "set2_lsp"\n[parameters]\nduration_s = [0.02]\n')
    users = tmp_path / "mn.toml"
    users.write_text('scenario = "mine/set2_lsp.toml"\n[parameters]\nduration_s = [0.02]\n')
    a = {r.run_id for r in S.plan_runs(S.load_sweep(packaged))}
    b = {r.run_id for r in S.plan_runs(S.load_sweep(users))}
    assert len(a) == len(b) == 2 and not a & b


def test_run_id_hashes_the_model_files_and_the_code():
    """The id changes with the model files' digests and the code version (exo_pin.provenance),
    and with nothing else but the scenario, the swept values and the controller."""
    from exo_pin import provenance
    from exo_pin import sweep as S
    from exo_pin.scenarios import find_scenario, load_scenario

    s = load_scenario(find_scenario("set2_lsp"))
    models = provenance.model_files_digest()
    base = S.run_id(s, "FARC+C1", {"duration_s": 8.0}, models=models, code="v1")
    assert base == S.run_id(s, "FARC+C1", {"duration_s": 8.0}, models=dict(models), code="v1")
    assert base != S.run_id(s, "FARC+C2", {"duration_s": 8.0}, models=models, code="v1")
    assert base != S.run_id(s, "FARC+C1", {"duration_s": 8.0}, models={**models, "urdf": "0" * 64}, code="v1")
    assert base != S.run_id(s, "FARC+C1", {"duration_s": 8.0}, models=models, code="v2")
    assert base != S.run_id(
        s.with_overrides(["duration_s=7"]), "FARC+C1", {"duration_s": 8.0}, models=models, code="v1"
    )
    assert provenance.code_version().startswith("0.") and "+src." in provenance.code_version()


# ----------------------------------------------------------------------------- signals
def test_sigterm_run_keeps_the_partial_log_and_exits_143(tmp_path):
    """Issue 18: SIGTERM left no partial log and no metrics.json, and an earlier run's files
    stayed looking complete. Now: exit 143, the interrupted controller's log so far (loadable,
    marked interrupted), metrics.json with "status": "interrupted", the second controller never
    started and the earlier run's log of it removed."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "log_FARC_C2.npz").write_bytes(b"an earlier run's log")
    cmd = Command(tmp_path, "run", "set2_dsp", "--set", "duration_s=30", "--out", str(out), "--no-progress")
    try:
        _wait_for(lambda: "FARC+C1: simulating" in cmd.stderr, 90, cmd, "the first run to start")
        time.sleep(1.5)
        cmd.proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        code = cmd.wait(60)
    finally:
        cmd.stop()
    assert code == 143, cmd.stderr
    assert time.monotonic() - t0 < 20
    assert "interrupted by SIGTERM at t=" in cmd.stderr and "FARC+C2: simulating" not in cmd.stderr
    log = sim.SimulationLog.load_npz(out / "log_FARC_C1.npz")
    assert log.n > 10 and log.meta["status"] == "interrupted"
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "interrupted" and list(doc["runs"]) == ["FARC+C1"]
    assert doc["runs"]["FARC+C1"]["error"].startswith("interrupted by SIGTERM")
    assert not (out / "log_FARC_C2.npz").exists()


def test_ctrl_c_stops_a_multi_controller_run_with_130(tmp_path):
    """Issue 18: Ctrl-C during a multi-controller run started the next controller (exit 1 after
    7 s). Now SIGINT to the whole process group (what a terminal sends) stops the command:
    exit 130, no traceback, the next controller never starts."""
    out = tmp_path / "run"
    cmd = Command(tmp_path, "run", "set2_dsp", "--set", "duration_s=30", "--out", str(out), "--no-progress")
    try:
        _wait_for(lambda: "FARC+C1: simulating" in cmd.stderr, 90, cmd, "the first run to start")
        time.sleep(1.0)
        os.killpg(cmd.pid, signal.SIGINT)
        code = cmd.wait(60)
    finally:
        cmd.stop()
    assert code == 130, cmd.stderr
    assert "Traceback" not in cmd.stderr and "FARC+C2: simulating" not in cmd.stderr
    assert cmd.stderr.splitlines()[-1].startswith("exo-pin: interrupted by SIGINT at t=")
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"


@pytest.mark.slow
def test_sigterm_walk_keeps_the_partial_log(tmp_path):
    """SIGTERM during a walk: exit 143, log.npz so far and metrics.json "interrupted"."""
    out = tmp_path / "walk"
    cmd = Command(tmp_path, "walk", "--steps", "20", "--out", str(out), "--no-progress")
    try:
        _wait_for(lambda: "human: WalkingMotion" in cmd.stderr, 120, cmd, "the walk to start")
        time.sleep(3.0)
        cmd.proc.send_signal(signal.SIGTERM)
        code = cmd.wait(60)
    finally:
        cmd.stop()
    assert code == 143, cmd.stderr
    log = sim.SimulationLog.load_npz(out / "log.npz")
    assert log.n > 10 and log.meta["status"] == "interrupted"
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "interrupted" and doc["samples"] == log.n


@pytest.mark.slow
def test_sigterm_reproduce_stops_its_pool_and_says_what_was_done(tmp_path):
    """SIGTERM during ``reproduce --quick --jobs 2``: exit 143, the pool's workers gone,
    metrics.json "interrupted" listing the runs whose results reached it (their logs are on
    disk; a worker's log of a run whose result was still on its way may be there too)."""
    out = tmp_path / "rq"
    cmd = Command(tmp_path, "reproduce", "--quick", "--jobs", "2", "--out", str(out), "--no-progress")
    try:
        _wait_for(lambda: ": done, " in cmd.stderr, 240, cmd, "a first run to be reported")
        children = descendants(cmd.pid)
        cmd.proc.send_signal(signal.SIGTERM)
        code = cmd.wait(60)
    finally:
        cmd.stop()
    assert code == 143, cmd.stderr
    _wait_for(lambda: not any(alive(c) for c in children), 30, None, "no orphans")
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "interrupted" and 1 <= len(doc["runs_done"]) < 16
    for run in doc["runs_done"].values():
        assert (out / run["log"]).is_file()


# ----------------------------------------------------------------------------- sweeps
def _spawned_workers(pid: int) -> list[int]:
    out = []
    for child in descendants(pid):
        try:
            if b"spawn_main" in Path(f"/proc/{child}/cmdline").read_bytes():
                out.append(child)
        except OSError:
            continue
    return out


def test_a_dead_pool_worker_is_retried_not_recorded_failed(tmp_path):
    """Issue 18: one dead pool worker marked every remaining run failed (BrokenProcessPool).
    Now the runs it may have been running are run again: SIGKILL one worker mid-sweep and
    every row is ok, exit 0, the retry reported."""
    spec = tmp_path / "spec.toml"
    spec.write_text(SHORT.format("1.0, 1.05, 1.1, 1.15"))
    out = tmp_path / "out"
    cmd = Command(tmp_path, "sweep", str(spec), "--out", str(out), "--workers", "2", "--no-progress")
    try:
        _wait_for(lambda: len(_rows(out / "results.csv")) >= 1, 180, cmd, "a first row")
        os.kill(_spawned_workers(cmd.pid)[0], signal.SIGKILL)
        code = cmd.wait(300)
    finally:
        cmd.stop()
    rows = _rows(out / "results.csv")
    assert code == 0, (cmd.stdout, cmd.stderr, rows)
    assert [r["status"] for r in rows] == ["ok"] * 4, rows
    assert "a worker process died; running" in cmd.stderr and "4 ran, 0 from before, 0 failed" in cmd.stdout


def _kill_own_worker_once(marker: str) -> int:
    """A task that kills its worker the first time it runs (the marker file says it did)."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died once")
        os.kill(os.getpid(), signal.SIGKILL)
    return 1


def test_runner_retries_only_the_runs_of_the_dead_worker(tmp_path):
    """A task whose worker dies once succeeds on its retry and the others are not charged:
    every task gives its result, none is lost."""
    from exo_pin.sweep.runner import run_tasks

    tasks = [str(tmp_path / f"m{k}") for k in range(2)] + [str(tmp_path / "m0")] * 3
    (tmp_path / "m1").write_text("never dies")
    got, lost = [], []
    run_tasks(
        _kill_own_worker_once,
        tasks,
        on_result=got.append,
        on_lost=lambda t, e: lost.append(e) or -1,
        workers=2,
    )
    assert got == [1] * 5 and not lost


def test_a_killed_sweep_leaves_no_orphans_and_an_honest_sweep_json(tmp_path):
    """Issue 18: after a killed sweep its pool workers and resource tracker stayed alive and
    sweep.json said running. SIGTERM: exit 143, every child gone, sweep.json "interrupted" with
    as many ok runs as results.csv rows. SIGKILL (nothing can run in the parent): the workers
    die with it (PR_SET_PDEATHSIG) and sweep.json counts what results.csv holds (or lags it by
    the one run written last, if the kill fell between the two writes)."""
    spec = tmp_path / "spec.toml"
    spec.write_text(SHORT.format(", ".join(f"{1.0 + 0.05 * k:.2f}" for k in range(8))))
    for sig, code, state in ((signal.SIGTERM, 143, "interrupted"), (signal.SIGKILL, -9, "running")):
        out = tmp_path / f"out-{sig.name}"
        cmd = Command(tmp_path, "sweep", str(spec), "--out", str(out), "--workers", "2", "--no-progress")
        try:
            _wait_for(lambda out=out: len(_rows(out / "results.csv")) >= 2, 180, cmd, "two rows")
            children = descendants(cmd.pid)
            assert len(_spawned_workers(cmd.pid)) == 2
            os.kill(cmd.pid, sig)
            got = cmd.wait(60)
        finally:
            cmd.stop()
        assert got == code, cmd.stderr
        _wait_for(lambda children=children: not any(alive(c) for c in children), 30, None, "no orphans")
        summary = json.loads((out / "sweep.json").read_text())["summary"]
        rows = _rows(out / "results.csv")
        assert summary["state"] == state and 2 <= len(rows) < 8, summary
        # SIGTERM: written on the way out; SIGKILL may land between results.csv and sweep.json
        counted = [len(rows)] if sig == signal.SIGTERM else [len(rows) - 1, len(rows)]
        assert summary["ok"] in counted, (summary, len(rows))


def test_two_commands_cannot_share_an_output_folder(tmp_path):
    """Issue 18: two sweeps into one folder lost rows (3 of 6 kept); two runs mixed their
    files. Now the second command stops at once (exit 2, one line naming the holder) and the
    first writes all its rows."""
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(SHORT.format("0.5, 0.51, 0.52"))
    b.write_text(SHORT.format("0.6, 0.61, 0.62"))
    out = tmp_path / "out"
    lock = out / ".exo-pin.lock"
    first = Command(tmp_path, "sweep", str(a), "--out", str(out), "--workers", "1", "--no-progress")
    try:
        _wait_for(lambda: lock.is_file() and lock.stat().st_size > 0, 60, first, "the lock")
        second = _cli("sweep", str(b), "--out", str(out), "--workers", "1", "--no-progress", timeout=60)
        run = _cli(
            "run", "set2_lsp", "--set", "duration_s=0.02", "--out", str(out), "--no-progress", timeout=60
        )
        code = first.wait(300)
    finally:
        first.stop()
    for proc in (second, run):
        assert proc.returncode == 2
        line = _one_error_line(proc.stderr)
        assert (
            f"output folder {out} is in use by another exo-pin command (pid {first.pid}: exo-pin sweep"
            in line
        )
    assert code == 0, first.stderr
    assert len(_rows(out / "results.csv")) == 3 and not (out / "metrics.json").exists()
    again = _cli("sweep", str(b), "--out", str(out), "--workers", "1", "--no-progress", timeout=300)
    assert again.returncode == 0 and len(_rows(out / "results.csv")) == 6  # the lock is released


def _limit_file_size(kib: int):
    def set_limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (kib * 1024, kib * 1024))

    return set_limit


def test_a_write_failure_keeps_what_was_done_names_the_file_and_exits_1(tmp_path):
    """Issue 18: a write failure (disk full, a file-size limit) lost the runs done and was
    reported as bad input (exit 2). Under a file-size limit: exit 1, the file named; run:
    metrics.json "write_failed"; sweep: the rows before kept, sweep.json counting just them, and
    a resume without the limit completes the sweep."""
    out = tmp_path / "run"
    proc = _cli("run", "set2_lsp", "--set", "duration_s=2", "--out", str(out), "--no-progress",
                timeout=120, preexec_fn=_limit_file_size(100))  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert f"error: could not write {out / 'log_FARC_C1.npz'}: File too large" in proc.stderr.splitlines()[-1]
    assert json.loads((out / "metrics.json").read_text())["status"] == "write_failed"
    spec = tmp_path / "spec.toml"
    spec.write_text(SHORT.format(", ".join(f"{0.02 + 0.002 * k:.3f}" for k in range(16))))
    swept = tmp_path / "sweep"
    proc = _cli("sweep", str(spec), "--out", str(swept), "--workers", "1", "--no-progress",
                timeout=300, preexec_fn=_limit_file_size(6))  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert f"could not write {swept / 'results.csv'}: File too large" in proc.stderr
    rows = _rows(swept / "results.csv")
    summary = json.loads((swept / "sweep.json").read_text())["summary"]
    assert 1 <= len(rows) < 16 and summary["ok"] == len(rows) and summary["state"] == "write_failed"
    proc = _cli("sweep", str(spec), "--out", str(swept), "--workers", "1", "--no-progress", timeout=300)
    assert proc.returncode == 0 and f"{16 - len(rows)} ran, {len(rows)} from before" in proc.stdout


# ----------------------------------------------------------------------------- dask
def test_dask_scheduler_without_workers_is_a_clear_error(tmp_path):
    """Issue 18: an external scheduler with no workers waited silently forever. Now, with
    --worker-timeout 3: exit 2 within 20 s, one line; nothing but the lock file written."""
    from distributed import LocalCluster

    spec = tmp_path / "spec.toml"
    spec.write_text(SHORT.format("0.02"))
    out = tmp_path / "out"
    with LocalCluster(n_workers=0, dashboard_address=None, processes=True) as cluster:
        t0 = time.monotonic()
        proc = _cli("sweep", str(spec), "--backend", "dask", "--scheduler", cluster.scheduler_address,
                    "--worker-timeout", "3", "--out", str(out), "--no-progress", timeout=60)  # fmt: skip
        elapsed = time.monotonic() - t0
    assert proc.returncode == 2 and elapsed < 20
    line = _one_error_line(proc.stderr)
    assert f"--scheduler {cluster.scheduler_address}: the scheduler has no worker after 3 s" in line
    assert sorted(p.name for p in out.iterdir()) == [".exo-pin.lock"]


@pytest.mark.slow
def test_a_killed_dask_worker_is_retried(tmp_path):
    """A dask LocalCluster worker killed mid-sweep: the scheduler runs its task again on a
    restarted worker; every row ok, exit 0."""
    spec = tmp_path / "spec.toml"
    spec.write_text(SHORT.format("1.0, 1.05, 1.1, 1.15"))
    out = tmp_path / "out"
    cmd = Command(
        tmp_path,
        "sweep",
        str(spec),
        "--backend",
        "dask",
        "--out",
        str(out),
        "--workers",
        "2",
        "--no-progress",
    )
    try:
        _wait_for(lambda: len(_rows(out / "results.csv")) >= 1, 180, cmd, "a first row")
        os.kill(_spawned_workers(cmd.pid)[0], signal.SIGKILL)
        code = cmd.wait(300)
    finally:
        cmd.stop()
    assert code == 0, cmd.stderr
    assert [r["status"] for r in _rows(out / "results.csv")] == ["ok"] * 4
