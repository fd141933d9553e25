"""Parameter sweeps over a scenario or over the walk (``exo-pin sweep SPEC.toml``), on a local
process pool or on a dask cluster.

A sweep spec is a TOML file::

    scenario = "set2_lsp"              # a packaged scenario name or a .toml path (relative
                                       # paths: to the current folder, else to the spec's folder)
    controllers = ["FARC+C1", "FARC+C2"]   # optional; default: the scenario's controllers
    mode = "grid"                      # "grid" (default): every combination of the values;
                                       # "random": `samples` points drawn with `seed`
    samples = 16                       # random only: number of points (>= 1)
    seed = 0                           # random only: the generator's seed (default 0)

    [fixed]                            # optional: set in every run, not a column
    duration_s = 0.3

    [parameters]                       # dotted scenario keys (quoted, or as nested tables)
    "payload.mass_kg" = [0.0, 2.72]                    # grid: a non-empty list of values
    "interface.damping_translational_Ns_per_m" = { low = 0.0, high = 50.0, log = false }  # random

Supported keys (``[parameters]`` and ``[fixed]``) are the scenario keys :mod:`exo_pin.scenarios`
accepts for ``exo-pin run --set``, except the ones that change what is being compared:

- ``duration_s``, ``steady_from_s``, ``dt_s`` (numbers [s]), ``log_every`` (integer >= 10 here,
  grid only);
- ``human.right_sole_x_m`` (DSP only);
- ``interface.stiffness_translational_N_per_m``, ``interface.stiffness_rotational_Nm_per_rad``,
  ``interface.damping_translational_Ns_per_m``, ``interface.damping_rotational_Nms_per_rad``
  (interaction only);
- ``payload.mass_kg`` (0 means *no payload*: the scenario's ``[payload]`` is removed for that
  run), ``payload.body`` (a link name, grid only), ``payload.com_m`` (3 numbers, grid only).

The hydraulic parameters (e.g. the bulk modulus) and the controller gains are not scenario
keys (they come from the packaged ``hydraulics.toml`` and :mod:`exo_pin.control.presets`), so
they cannot be swept. ``description``, ``phase``, ``task``, ``paper_set``, ``controllers`` and
``human.reference`` are not sweepable either (``controllers`` is the spec's own key).

Random ranges ``{low, high, log}`` are for number keys; ``log = true`` draws log-uniformly
(needs ``low > 0``). Every problem (unknown key, wrong type, an empty grid, ``low > high``, an
unknown scenario, a value the scenario rejects) raises :class:`SweepError` on one line naming
the spec file and the key, before anything runs: every run's scenario is built up front.

A sweep has at most :data:`exo_pin.limits.MAX_SWEEP_RUNS` runs unless ``max_runs``
(``--max-runs``) allows more; they are counted (:func:`count_runs`) before anything is planned.

A run is (parameter values, controller); its id hashes what its numbers depend on
(:func:`run_id`): every value of its resolved scenario (whatever file or override they came
from), the swept values, the controller, the model files' contents and the code version
(:mod:`exo_pin.provenance`). Results go to ``DIR/results.csv`` (one row per run: run id,
controller, the parameter columns, status ``ok``/``failed``/``lost``, the error on one line,
``failed_at_s``, times, then the flattened metrics, see :func:`metric_columns`), rewritten
atomically after every finished run; ``DIR/sweep.json`` (the spec and a summary) and
``DIR/summary.png`` (the main metric against the first parameter, one line per controller,
failed runs as black crosses on the x axis). A run that fails is a row with its error; re-running
the same sweep into the same folder skips the runs whose id is already ``ok`` or ``failed`` and
runs the others, ``lost`` ones included (a run whose worker process died on every retry, see
:mod:`~exo_pin.sweep.runner`). An edited scenario, URDF, hydraulics.toml or code gives new ids,
so a resumed sweep simulates them again (the old rows stay in the file, untouched).

A walk sweep has ``task = "walk"`` instead of ``scenario``; its ``[fixed]`` and
``[parameters]`` keys are ``exo-pin walk``'s (``speed_m_per_s``, ``payload_kg``,
``wearer_mass_kg``, ``mu``, ``steps``, ``cadence``, ``step_length``, ``payload_known``,
``contact``, ``log_rate``, ...; :mod:`~exo_pin.sweep.walk` has the table), validated the same
way, with the walk's sizing metrics as its results.csv columns and a summary figure of the
back force and the hydraulic power (:mod:`~exo_pin.sweep.walk_figure`)::

    task = "walk"
    [fixed]
    steps = 4
    wearer_mass_kg = 75.0
    [parameters]
    speed_m_per_s = [0.3, 0.6, 1.0]    # cadence and step length by a constant walk ratio
    payload_kg = [0.0, 20.0]

The package: :mod:`~exo_pin.sweep.spec` (the spec and its validation),
:mod:`~exo_pin.sweep.plan` (the runs and their ids), :mod:`~exo_pin.sweep.rows` (results.csv's
rows, what a worker runs), :mod:`~exo_pin.sweep.runner` (the process-pool runner that
``exo-pin reproduce`` uses too, with :mod:`~exo_pin.sweep.dask_runner`, its dask backend) and
:mod:`~exo_pin.sweep.run` (:func:`run_sweep`); :mod:`~exo_pin.sweep.walk` and
:mod:`~exo_pin.sweep.walk_figure` (walk sweeps).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ..exceptions import SweepError
from .plan import SweepRun, count_runs, plan_runs, run_id
from .rows import (
    BASE_COLUMNS,
    STATUS_COLUMNS,
    STATUSES,
    TIMING_COLUMNS,
    csv_cell,
    execute_run,
    flatten_metrics,
    main_metric,
    metric_columns,
)
from .run import BACKENDS, SweepResult, run_sweep
from .runner import RUNNER_BACKENDS, RunProgress, run_tasks
from .spec import SUPPORTED_KEYS, RandomRange, SweepSpec, load_sweep

__all__ = [
    "BACKENDS",
    "BASE_COLUMNS",
    "RUNNER_BACKENDS",
    "STATUSES",
    "STATUS_COLUMNS",
    "SUPPORTED_KEYS",
    "TIMING_COLUMNS",
    "RandomRange",
    "RunProgress",
    "SweepError",
    "SweepResult",
    "SweepRun",
    "SweepSpec",
    "count_runs",
    "csv_cell",
    "execute_run",
    "flatten_metrics",
    "load_sweep",
    "main_metric",
    "metric_columns",
    "plan_runs",
    "run_id",
    "run_sweep",
    "run_tasks",
    "summary_figure",
]


def summary_figure(spec: SweepSpec, runs: Sequence[SweepRun], rows: Mapping[str, Mapping[str, str]]):
    """The sweep's summary figure; it lives in :func:`exo_pin.plots.sweep_summary_figure` (this
    name is kept for existing callers; matplotlib is imported on first use)."""
    from ..plots import sweep_summary_figure

    return sweep_summary_figure(spec, runs, rows)
