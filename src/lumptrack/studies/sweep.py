"""Many closed-loop runs from a list of cases, on any :class:`concurrent.futures.Executor`.

A :class:`Case` is a small, frozen, picklable description — a robot name, parameters and
a seed — and a *runner* is a top-level function ``runner(case) -> dict of metrics``. Only
cases and rows cross process boundaries: every worker loads its robots itself (once per
process), so no Pinocchio object is ever pickled.

:func:`run_sweep` runs the cases on a process pool by default, or on any executor the
user passes — a Dask cluster through ``distributed.Client(...).get_executor()``. A case
that fails (the run diverges, a parameter is bad) becomes a row with ``status =
"failed"`` and its error, and every other case still runs. Rows are ordered by case
index and every random draw is seeded per case, so the table is the same whatever the
executor and however many workers.

The default runner, :func:`run_arm_case`, is
:func:`~lumptrack.studies.scenarios.arm_tracking_scenario` with the robust controller;
point a sweep at another experiment by passing another top-level runner.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import csv
import inspect
import math
import os
import threading
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from itertools import product
from pathlib import Path

import numpy as np

from lumptrack._compat import _UNSET
from lumptrack._lifetime import Interrupted
from lumptrack._progress import Progress
from lumptrack.errors import MissingDependencyError, SettingsError, SweepExecutorError
from lumptrack.files import atomic_write
from lumptrack.sim.io import read_json, write_json

Scalar = int | float | str | bool


@dataclass(frozen=True)
class Case:
    """One run of a sweep.

    Attributes:
        robot: Registry name of the robot (see :func:`lumptrack.model.robots.robot_names`).
        parameters: Parameters of the run as ``(name, value)`` pairs, sorted by name;
            a mapping is accepted and converted. Values are numbers, strings or booleans.
        seed: Seed of any randomness inside the run (≥ 0).
    """

    robot: str
    parameters: tuple[tuple[str, Scalar], ...] | Mapping[str, Scalar] = ()
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.robot, str) or not self.robot:
            raise SettingsError(f"case robot must be a registry name, got {self.robot!r}")
        items = dict(self.parameters).items()
        clean = []
        for name, value in sorted(items):
            if isinstance(value, np.generic):
                value = value.item()
            if not isinstance(value, int | float | str | bool):
                raise SettingsError(
                    f"case parameter {name!r} must be a number, string or boolean, got "
                    f"{type(value).__name__} {value!r}"
                )
            if name in ("robot", "seed", "index", "status", "error"):
                raise SettingsError(f"case parameter name {name!r} is reserved by the table")
            clean.append((str(name), value))
        object.__setattr__(self, "parameters", tuple(clean))
        if int(self.seed) != self.seed or self.seed < 0:
            raise SettingsError(f"case seed must be an integer ≥ 0, got {self.seed}")
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def params(self) -> dict[str, Scalar]:
        """The parameters as a dictionary."""
        return dict(self.parameters)


# -- making cases ----------------------------------------------------------------------------


def monte_carlo_cases(
    robot: str,
    n: int,
    *,
    seed: int = 0,
    ranges: Mapping[str, tuple[float, float]],
    fixed: Mapping[str, Scalar] | None = None,
) -> list[Case]:
    """``n`` cases with parameters drawn uniformly, each from its own seeded generator.

    Case ``i`` draws from ``numpy.random.default_rng((seed, i))``, so a case's draw does
    not depend on ``n`` or on which worker runs it.

    Args:
        robot: Registry name.
        n: Number of cases (≥ 1).
        seed: Seed of the whole study (≥ 0).
        ranges: Parameter name → ``(low, high)`` of its uniform draw.
        fixed: Parameters shared by every case.
    """
    if int(n) != n or n < 1:
        raise SettingsError(f"n must be an integer ≥ 1, got {n}")
    for name, bounds in ranges.items():
        low, high = (float(b) for b in bounds)
        if not (np.isfinite(low) and np.isfinite(high) and low <= high):
            raise SettingsError(f"range of {name!r} must be finite with low ≤ high, got {bounds}")
    cases = []
    for i in range(int(n)):
        rng = np.random.default_rng((int(seed), i))
        draw = {name: float(rng.uniform(*bounds)) for name, bounds in sorted(ranges.items())}
        cases.append(Case(robot, {**(fixed or {}), **draw}, seed=int(seed) * 1_000_003 + i))
    return cases


def grid_cases(
    robots: str | Sequence[str],
    grid: Mapping[str, Sequence[Scalar]] | None = None,
    *,
    fixed: Mapping[str, Scalar] | None = None,
    seed: int = 0,
) -> list[Case]:
    """Every combination of robots and parameter values (robots vary slowest).

    Args:
        robots: One registry name or several.
        grid: Parameter name → values to try.
        fixed: Parameters shared by every case.
        seed: Seed given to every case.
    """
    robots = [robots] if isinstance(robots, str) else list(robots)
    grid = dict(grid or {})
    names = sorted(grid)
    cases = []
    for name in robots:
        for values in product(*(grid[k] for k in names)):
            cases.append(
                Case(name, {**(fixed or {}), **dict(zip(names, values, strict=True))}, seed)
            )
    return cases


# -- the default runner ----------------------------------------------------------------------


def case_parameters(
    case: Case, scenario: Callable, *, run: Mapping[str, float], runner: str
) -> tuple[dict, dict[str, float]]:
    """Split a case's parameters into the scenario's keywords and the run's settings.

    The scenario's keyword-only parameters are what a case may set, besides the run's own
    (``run``, with their defaults); both runners of this package take their case
    parameters this way, so what a case understands is read off the scenario itself.

    Args:
        case: The case.
        scenario: The scenario function (e.g. ``arm_tracking_scenario``).
        run: The run's settings and their defaults (``duration``, ``transient``).
        runner: The runner's name, for messages.

    Raises:
        SettingsError: An unknown parameter (the message lists the known ones).
    """
    accepted = [
        name
        for name, p in inspect.signature(scenario).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and name not in run
        and p.default is not _UNSET  # an old name kept for one release
    ]  # fmt: skip
    unknown = set(case.params) - set(accepted) - set(run)
    if unknown:
        raise SettingsError(
            f"unknown case parameters {sorted(unknown)}; {runner} understands "
            f"{', '.join([*accepted, *run])}"
        )
    settings = {k: float(case.params.get(k, default)) for k, default in run.items()}
    return {k: v for k, v in case.params.items() if k in accepted}, settings


@cache
def _robot(name: str):
    from lumptrack.model.robots import load_robot

    return load_robot(name)


def run_arm_case(case: Case) -> dict[str, float]:
    """Run :func:`~lumptrack.studies.scenarios.arm_tracking_scenario` for one case.

    Parameters understood: those of ``arm_tracking_scenario`` (``mass_scale``,
    ``friction_scale``, ``lam``, ``omega_c``, ``Ts``, ``substeps``, ``amplitude``,
    ``reference``) and ``duration`` [s] (default 3) and ``transient`` [s] (default 1) of
    the run. Without ``lam`` and ``omega_c`` the settings are the tuner's
    (:func:`lumptrack.tune`, ``tuned=True``); with either, the scenario's.

    Returns:
        Scalar metrics: ``rms_joint_error`` and ``max_joint_error`` (worst joint) [rad
        or m], ``rms_ee_error``, ``max_ee_error`` [m], ``peak_torque`` (worst joint) [N·m].

    Raises:
        SettingsError: An unknown parameter (the message lists the known ones).
        SimulationDivergedError: The run diverged.
    """
    from lumptrack.sim.metrics import tracking_metrics
    from lumptrack.sim.simulate import simulate
    from lumptrack.studies.scenarios import arm_tracking_scenario

    kwargs, run = case_parameters(
        case, arm_tracking_scenario, run={"duration": 3.0, "transient": 1.0},
        runner="run_arm_case",
    )  # fmt: skip
    duration, transient = run["duration"], run["transient"]
    robot = _robot(case.robot)
    no_gains = "lam" not in kwargs and "omega_c" not in kwargs  # none given: the tuner's
    tuned = bool(kwargs.pop("tuned", no_gains))
    sc = arm_tracking_scenario(robot, duration=duration, tuned=tuned, **kwargs)
    result = simulate(sc.plant, sc.robust(), sc.reference, duration=duration)
    return _arm_metrics(tracking_metrics(result, robot, transient=transient))


def run_arm_cases(cases: Sequence[Case]) -> list[dict[str, float] | str]:
    """:func:`run_arm_case` for many cases, stepped together where they can be.

    The cases that share a robot, a duration, a control period and plant substeps (and
    run the compiled robust loop) are run by one
    :func:`~lumptrack.sim.batch.simulate_batch` call, which gives each case the bits
    :func:`~lumptrack.sim.simulate.simulate` gives it, so the metrics equal
    :func:`run_arm_case`'s.

    Args:
        cases: The cases.

    Returns:
        Per case, its metrics, or the reason it was not batched (a string): the sweep
        then runs it alone with :func:`run_arm_case` (which also reports its error).
    """
    from lumptrack.sim.batch import BatchCase, simulate_batch
    from lumptrack.sim.metrics import tracking_metrics
    from lumptrack.sim.plant import Plant
    from lumptrack.studies.scenarios import arm_tracking_scenario

    out: list[dict[str, float] | str] = []
    groups: dict[tuple, list[tuple[int, BatchCase, float]]] = {}
    for i, case in enumerate(cases):
        try:
            kwargs, run = case_parameters(
                case, arm_tracking_scenario, run={"duration": 3.0, "transient": 1.0},
                runner="run_arm_case",
            )  # fmt: skip
            robot = _robot(case.robot)
            no_gains = "lam" not in kwargs and "omega_c" not in kwargs
            tuned = bool(kwargs.pop("tuned", no_gains))
            sc = arm_tracking_scenario(robot, duration=run["duration"], tuned=tuned, **kwargs)
            controller = sc.robust()
        except Exception as exc:  # noqa: BLE001 - run alone, which records the error
            out.append(f"its set-up failed ({type(exc).__name__})")
            continue
        plant = sc.plant
        if not (
            getattr(controller, "runs_compiled", False)
            and isinstance(plant, Plant)
            and plant.runs_compiled
        ):
            out.append("its controller or plant does not run the compiled loop")
            continue
        out.append("")
        key = (case.robot, run["duration"], getattr(controller, "Ts", None), plant.substeps)
        groups.setdefault(key, []).append(
            (i, BatchCase(plant, controller, sc.reference), run["transient"])
        )
    for (name, duration, _, _), members in groups.items():
        if len(members) < 2:
            out[members[0][0]] = (
                "no other case of its chunk shares its robot, duration, period and substeps"
            )
            continue
        try:
            results = simulate_batch([m[1] for m in members], duration=duration)
        except Exception as exc:  # noqa: BLE001 - each case alone, which isolates the failure
            for i, _, _ in members:
                out[i] = f"its batch failed ({type(exc).__name__})"
            continue
        robot = _robot(name)
        for (i, _, transient), result in zip(members, results, strict=True):
            out[i] = _arm_metrics(tracking_metrics(result, robot, transient=transient))
    return out


def _arm_metrics(m) -> dict[str, float]:
    return {
        "rms_joint_error": float(m.rms_joint_error.max()),
        "max_joint_error": float(m.max_joint_error.max()),
        "rms_ee_error": m.rms_ee_error,
        "max_ee_error": m.max_ee_error,
        "peak_torque": float(m.peak_torque.max()),
    }


run_arm_case.batch = run_arm_cases
"""The batch form a sweep uses: a runner's ``batch`` attribute, ``batch(cases) -> [metrics
or the reason a case was not batched]``."""


# -- running ---------------------------------------------------------------------------------


_STARTED = None  # in a worker of the default pool: the queue that hears which case starts


def _init_worker(started, parent: int) -> None:
    """Initializer of the default pool's workers.

    A worker ignores SIGINT (the parent handles Ctrl-C and stops the workers itself),
    dies with the parent even on SIGKILL, and reports each case it starts on ``started``.
    """
    import signal

    from lumptrack._lifetime import die_with_parent

    global _STARTED
    _STARTED = started
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(signal.SIGKILL, parent=parent)  # exits now if the caller is gone


_CALLER: int | None = None
"""Pid of the process whose main thread runs :func:`run_sweep` (set while it runs)."""


def _is_the_users_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is the user's own Ctrl-C or SIGTERM, not a case's.

    Only the main thread of the process running the sweep receives the user's signals;
    a case runs there only on an executor that runs cases inline.
    """
    return (
        isinstance(exc, KeyboardInterrupt | Interrupted)
        and os.getpid() == _CALLER
        and threading.current_thread() is threading.main_thread()
    )


def _run_one(runner: Callable[[Case], Mapping[str, float]], index: int, case: Case) -> dict:
    """One row of the table; a failure is recorded, never raised.

    A runner that raises (any :class:`BaseException`: ``sys.exit``, a
    ``KeyboardInterrupt`` of its own), returns no mapping, or returns a metric that is
    not a real number (a string, a complex, an array) gives a failed row naming the
    problem. Only the user's own interrupt goes through (see
    :func:`_is_the_users_interrupt`).
    """
    if _STARTED is not None:
        _STARTED.put(index)
    return _row(index, case, lambda: runner(case))


def _run_chunk(runner: Callable[[Case], Mapping[str, float]], indices: list[int],
               cases: list[Case]) -> list[tuple[dict, str]]:  # fmt: skip
    """Rows of a chunk of cases run by ``runner.batch``, each with how it ran.

    A case the batch form did not run (it returns the reason) runs alone with ``runner``.
    A batch form that raises runs every case of the chunk alone. Returns ``(row, how)``
    per case, ``how`` being ``""`` for a batched case, else why it ran alone.
    """
    if _STARTED is not None:
        for index in indices:
            _STARTED.put(index)
    try:
        outcomes = list(runner.batch(cases))
        if len(outcomes) != len(cases):
            raise SettingsError(
                f"the runner's batch form returned {len(outcomes)} results for {len(cases)} cases"
            )
    except BaseException as exc:  # noqa: BLE001 - every case alone then, which records errors
        if _is_the_users_interrupt(exc):
            raise
        outcomes = [f"the runner's batch form failed ({type(exc).__name__})"] * len(cases)
    rows = []
    for index, case, outcome in zip(indices, cases, outcomes, strict=True):
        if isinstance(outcome, str):
            rows.append((_row(index, case, lambda case=case: runner(case)), outcome or "?"))
        else:
            rows.append((_row(index, case, lambda outcome=outcome: outcome), ""))
    return rows


def _row(index: int, case: Case, compute: Callable[[], Mapping[str, float]]) -> dict:
    """One row from ``compute()``'s metrics; a failure is recorded, never raised."""
    row: dict = {"index": index, "robot": case.robot, "seed": case.seed, **case.params}
    try:
        metrics = {str(name): _metric(name, value) for name, value in dict(compute()).items()}
    except BaseException as exc:  # noqa: BLE001 - recorded in the row, with its type and place
        if _is_the_users_interrupt(exc):
            raise
        where = traceback.extract_tb(exc.__traceback__)[-1]
        row.update(
            status="failed",
            error=f"{type(exc).__name__}: {exc} (at {Path(where.filename).name}:{where.lineno})",
        )
        return row
    row.update(status="ok", error="")
    row.update(metrics)
    return row


def _metric(name, value) -> float | None:
    """A metric as a float (``None`` for a non-finite one); anything else is refused."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise SettingsError(
            f"the runner returned metric {name!r} = {value!r} ({type(value).__name__}); "
            "every metric must be a real number"
        )
    value = float(value)
    return value if math.isfinite(value) else None


class SweepInterrupted(KeyboardInterrupt):  # noqa: N818 - it is a KeyboardInterrupt
    """Ctrl-C (or SIGTERM) stopped :func:`run_sweep`; the completed rows are in ``table``.

    It is a :class:`KeyboardInterrupt`, so a script still stops; catch it to keep the work:
    ``except SweepInterrupted as stop: stop.table.to_json(...)``.

    Attributes:
        table: Every case's row: completed ones as usual, the others with ``status =
            "interrupted"`` and no metrics.
    """

    def __init__(self, table: SweepTable):
        done = sum(row["status"] != "interrupted" for row in table.rows)
        super().__init__(f"sweep interrupted after {done} of {len(table)} cases")
        self.table = table


WORKER_DIED = "worker process died while running this case"
"""Start of the error of a case whose worker process ended abruptly (``os._exit``, a
segmentation fault, the out-of-memory killer)."""


def run_sweep(
    cases: Iterable[Case],
    runner: Callable[[Case], Mapping[str, float]] = run_arm_case,
    *,
    executor: concurrent.futures.Executor | None = None,
    max_workers: int | None = None,
    progress: bool = True,
    label: str = "sweep",
    batch: bool = True,
    units: Mapping[str, str] | None = None,
) -> SweepTable:
    """Run every case and gather one row per case; every completed row is kept.

    A case whose runner raises or returns a metric that is not a real number becomes a
    failed row. On the default process pool, a worker that dies (``os._exit``, a crash,
    the out-of-memory killer) fails the case it was running, with :data:`WORKER_DIED`,
    and the other cases go on on a fresh pool; the pool's workers ignore Ctrl-C and die
    with the caller, even on SIGKILL. The runner and every case are pickled before
    anything starts when they go to a process pool, so an unpicklable one is refused at
    once (other executors, Dask's cloudpickle, serialize their own way).

    Args:
        cases: The cases; row ``i`` of the table is case ``i``.
        runner: Top-level (picklable) function ``runner(case) -> {metric: value}``.
        executor: Where to run. Default: a process pool of ``max_workers`` made and shut
            down here. A Dask cluster: ``distributed.Client(...).get_executor()``. The
            executor passed is not shut down; if it breaks (a process pool whose worker
            died), every case it lost fails with :data:`WORKER_DIED` (which case killed
            the worker is unknown there; the default pool finds it).
        max_workers: Size of the default process pool; default ``os.cpu_count()``.
        progress: Show progress on stderr (a tqdm bar on a terminal or in a notebook,
            a few plain lines in a log).
        label: Text in front of the progress bar.
        batch: Run the cases that share a robot in chunks, each stepped together by the
            runner's batch form (its ``batch`` attribute, as :func:`run_arm_case` has:
            :func:`run_arm_cases`), about one chunk per worker and robot (at most
            :data:`BATCH_CHUNK` cases). The rows equal those of the cases run one by one;
            ``False`` runs every case alone. Which cases ran alone, and why, is in the
            table's ``info``.
        units: Units of the runner's own columns (name → pint-readable unit), over
            those the runner declares in a ``units`` attribute and :data:`COLUMN_UNITS`.

    Returns:
        The :class:`SweepTable`, ordered by case index, with the units of its columns.

    Raises:
        SettingsError: A case is not a :class:`Case`, or the runner or a case cannot be
            pickled for the worker processes.
        SweepInterrupted: Ctrl-C or SIGTERM; its ``table`` holds every completed row (the
            workers of the default pool are stopped before it is raised).
        SweepExecutorError: The executor given was lost (a Dask scheduler or cluster
            shut down): its ``table`` holds every completed row, the others ``"lost"``.
    """
    cases = list(cases)
    for case in cases:
        if not isinstance(case, Case):
            raise SettingsError(f"every case must be a lumptrack.studies.sweep.Case, got {case!r}")
    if executor is not None and max_workers is not None:
        raise SettingsError(
            "max_workers sizes the default process pool; with an executor given, size that "
            "executor instead (e.g. LocalCluster(n_workers=...))"
        )
    if max_workers is not None and (
        isinstance(max_workers, bool) or int(max_workers) != max_workers or max_workers < 1
    ):
        raise SettingsError(f"max_workers must be an integer ≥ 1, got {max_workers}")
    if not callable(runner):
        raise SettingsError(f"runner must be a function case -> metrics, got {runner!r}")
    if executor is None or isinstance(executor, concurrent.futures.ProcessPoolExecutor):
        _check_picklable(runner, cases)  # others (Dask: cloudpickle) serialize their own way
    declared = {**dict(getattr(runner, "units", None) or {}), **dict(units or {})}
    bar = Progress(label, len(cases), unit="case") if progress else None
    failed = [0]
    workers = int(max_workers or os.cpu_count() or 1)
    rows: list[dict | None] = [None] * len(cases)
    alone: dict[int, str] = {}
    if not batch:
        why = "batch=False"
    elif getattr(runner, "batch", None) is None:
        why = "the runner has no batch form (a batch attribute)"
    else:
        why = None

    def chunks(pending: list[int]) -> list[list[int]]:
        if why is not None:
            return [[i] for i in pending]
        return _chunks(cases, pending, workers)

    def record(index: int, row: dict, how: str | None = None) -> None:
        rows[index] = row
        if how is None:
            how = why or "the only case of its robot in its chunk"
        if how:
            alone[index] = how
        else:
            alone.pop(index, None)
        if bar is not None:
            failed[0] += row["status"] != "ok"
            bar.update_to(bar.n + 1, postfix=f"{failed[0]} failed" if failed[0] else "")

    global _CALLER
    caller, _CALLER = _CALLER, os.getpid()
    try:
        pending = list(range(len(cases)))
        if executor is not None:
            pending = _run_on(executor, runner, cases, chunks(pending), record, None)
        while pending:  # the default pool, fresh after every worker death
            pending = _run_isolating_deaths(runner, cases, pending, record, workers, chunks)
    except (KeyboardInterrupt, Interrupted) as stop:  # Ctrl-C, or SIGTERM made an exception
        table = SweepTable(rows=tuple(_interrupted_rows(rows, cases)), units=declared)
        raise SweepInterrupted(table) from stop
    except _ExecutorLost as lost:
        error = f"the executor was lost: {lost.reason}"
        table = SweepTable(
            rows=tuple(_interrupted_rows(rows, cases, status="lost", error=error)), units=declared
        )
        done = sum(row["status"] != "lost" for row in table.rows)
        raise SweepExecutorError(
            f"the sweep's executor was lost after {done} of {len(table)} cases "
            f"({lost.reason}); the completed rows are in this error's table "
            "(except SweepExecutorError as e: e.table.to_json(...)); start the cluster "
            "again and run the lost cases",
            table=table,
        ) from lost.__cause__
    finally:
        _CALLER = caller
        if bar is not None:
            bar.close(stopped=bar.n < bar.total)
    reasons: dict[str, int] = {}
    for how in alone.values():
        reasons[how] = reasons.get(how, 0) + 1
    info = {"batched": len(cases) - len(alone), "alone": len(alone), "alone_why": reasons}
    return SweepTable(rows=tuple(rows), units=declared, info=info)


BATCH_CHUNK = 64
"""Most cases in one chunk of a batched sweep (one ``simulate_batch`` call)."""


def _chunks(cases: list[Case], pending: list[int], workers: int) -> list[list[int]]:
    """``pending`` split into chunks of one robot each, about one per worker and robot."""
    by_robot: dict[str, list[int]] = {}
    for i in pending:
        by_robot.setdefault(cases[i].robot, []).append(i)
    out = []
    for indices in by_robot.values():
        size = min(BATCH_CHUNK, max(1, math.ceil(len(indices) / workers)))
        if size < 2 and len(indices) > 1:
            size = 2  # fewer cases than workers: pairs still batch
        out += [indices[k : k + size] for k in range(0, len(indices), size)]
    return out


class _ExecutorLost(Exception):  # noqa: N818 - internal signal, turned into SweepExecutorError
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def _check_picklable(runner, cases: list[Case]) -> None:
    import pickle

    for what, value in [("runner", runner), *((f"case {i}", c) for i, c in enumerate(cases))]:
        try:
            pickle.dumps(value)
        except Exception as exc:  # noqa: BLE001 - any pickling failure means the same
            raise SettingsError(
                f"the {what} ({value!r}) cannot be sent to worker processes: "
                f"{type(exc).__name__}: {exc}; use a top-level function and plain values "
                "(or a ThreadPoolExecutor)"
            ) from None


def _interrupted_rows(
    rows: list[dict | None],
    cases: list[Case],
    *,
    status: str = "interrupted",
    error: str = "the sweep was interrupted",
) -> list[dict]:
    return [
        row
        if row is not None
        else {
            "index": i,
            "robot": c.robot,
            "seed": c.seed,
            **c.params,
            "status": status,
            "error": error,
        }  # fmt: skip
        for i, (row, c) in enumerate(zip(rows, cases, strict=True))
    ]


def _died_row(index: int, case: Case) -> dict:
    return {
        "index": index, "robot": case.robot, "seed": case.seed, **case.params,
        "status": "failed",
        "error": f"{WORKER_DIED} (BrokenProcessPool: the process ended without a result)",
    }  # fmt: skip


def _run_on(pool, runner, cases, chunks, record, started) -> list[int]:
    """Run the chunks of case indices on ``pool``; returns the cases lost to a broken pool.

    A chunk of one case runs that case alone; a longer one runs by ``runner.batch``.

    Without ``started`` (a user's executor, whose running cases are unknown) the lost
    cases are recorded as failed here and none is returned.
    """
    futures = {}
    lost = []
    try:
        for chunk in chunks:
            try:
                if len(chunk) == 1:
                    future = pool.submit(_run_one, runner, chunk[0], cases[chunk[0]])
                else:
                    future = pool.submit(_run_chunk, runner, chunk, [cases[i] for i in chunk])
                futures[future] = chunk
            except concurrent.futures.BrokenExecutor:
                lost += chunk
            except Exception as exc:  # a user's executor that is shut down or gone
                if started is not None:
                    raise
                raise _ExecutorLost(f"{type(exc).__name__}: {exc}") from exc
        for future in concurrent.futures.as_completed(futures):
            chunk = futures[future]
            try:
                row = future.result()
            except concurrent.futures.BrokenExecutor:
                lost += chunk
                continue
            except BaseException as exc:
                # _run_one never raises: this is the executor's own failure (a Dask
                # scheduler gone: CancelledError, a closed connection)
                if started is not None or isinstance(exc, KeyboardInterrupt | Interrupted):
                    raise
                reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                raise _ExecutorLost(reason) from exc
            if len(chunk) == 1:
                record(chunk[0], row)
            else:
                for index, (one, how) in zip(chunk, row, strict=True):
                    record(index, one, how)
    finally:
        for future in futures:
            future.cancel()
    if lost and started is None:  # a user's executor broke: its running cases are unknown
        for index in sorted(lost):
            record(index, _died_row(index, cases[index]))
        return []
    return sorted(lost)


def _run_isolating_deaths(runner, cases, pending, record, workers, chunks) -> list[int]:
    """One default pool over ``pending``; after a worker death, the cases it lost.

    The cases that had started when the pool broke are each rerun alone on a one-worker
    pool: the one that kills its worker again is the culprit and fails; the others
    complete. Cases that had not started are returned, for a fresh pool.
    """
    import multiprocessing

    context = multiprocessing.get_context()
    started = context.SimpleQueue()
    lost = _with_pool(workers, started, lambda pool: _run_on(pool, runner, cases,
                                                               chunks(pending), record,
                                                               started))  # fmt: skip
    if not lost:
        return []
    began = set()
    while not started.empty():
        began.add(started.get())
    suspects = [i for i in lost if i in began] or lost[:1]
    for index in suspects:
        alone = _with_pool(1, started, lambda pool, index=index: _run_on(
            pool, runner, cases, [[index]], record, started))  # fmt: skip
        if alone:
            record(index, _died_row(index, cases[index]))
    return [i for i in lost if i not in suspects]


def _with_pool(workers: int, started, work):
    pool = concurrent.futures.ProcessPoolExecutor(
        workers, initializer=_init_worker, initargs=(started, os.getpid())
    )
    try:
        return work(pool)
    except BaseException:
        _stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _stop_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Kill the pool's workers now (an interrupted sweep must not wait for its cases)."""
    processes = dict(getattr(pool, "_processes", None) or {})
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes.values():
        with contextlib.suppress(Exception):
            process.kill()
    for process in processes.values():
        with contextlib.suppress(Exception):
            process.join(5.0)


# -- the table -------------------------------------------------------------------------------

_LEADING = ("index", "robot", "seed")
_STATUS = ("status", "error")
_TEXT = (*_LEADING, *_STATUS)  # columns that never carry a unit

COLUMN_UNITS = {
    "mass_scale": "1",
    "friction_scale": "1",
    "armature_ratio": "1",
    "lam": "rad/s",
    "omega_c": "rad/s",
    "Ts": "s",
    "substeps": "1",
    "amplitude": "rad",
    "duration": "s",
    "transient": "s",
    "rms_joint_error": "rad",
    "max_joint_error": "rad",
    "rms_ee_error": "m",
    "max_ee_error": "m",
    "peak_torque": "N m",
}
"""Units of the columns the package's runners read and write, as pint and UDUNITS (CF
tools) parse them (``"1"``: dimensionless). A joint-space column is in the unit of a
revolute joint; :data:`COLUMN_UNITS_PRISMATIC` gives the unit it has when the worst joint
is prismatic. Columns without a unit (index, robot, seed, status, error, text
parameters) have none here."""

COLUMN_UNITS_PRISMATIC = {
    "amplitude": "m",
    "rms_joint_error": "m",
    "max_joint_error": "m",
    "peak_torque": "N",
}
"""Unit of a joint-space column where the joint that sets it is prismatic."""


@dataclass(frozen=True)
class SweepTable:
    """One row per case: its index, robot, seed, parameters, status, error and metrics.

    Attributes:
        rows: One dictionary per case, ordered by case index. A failed case has
            ``status = "failed"``, its error text, and no metric values.
        columns: Column names: index, robot, seed, parameters (sorted), status, error,
            then the metrics in the order the runner gave them.
        units: Unit of each numeric column that has one, as pint and UDUNITS parse it
            (``"1"``: dimensionless): the given ones over :data:`COLUMN_UNITS`, for the
            columns of the table only. A column of a runner's own is without a unit
            unless the runner declares it (a ``units`` mapping on the runner function,
            read by :func:`run_sweep`) or it is given here.
        info: How :func:`run_sweep` ran the cases: ``batched`` (cases stepped together),
            ``alone`` (cases run one by one) and ``alone_why`` (reason → number of cases).
            Not written to files.
    """

    rows: tuple[dict, ...]
    columns: tuple[str, ...] = field(default=())
    units: Mapping[str, str] = field(default_factory=dict)
    info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not self.columns:
            params, metrics = [], []
            for row in self.rows:
                status_at = list(row).index("status") if "status" in row else len(row)
                for i, key in enumerate(row):
                    if key in _LEADING or key in _STATUS:
                        continue
                    target = params if i < status_at else metrics
                    if key not in params and key not in metrics:
                        target.append(key)
            object.__setattr__(self, "columns", (*_LEADING, *sorted(params), *_STATUS, *metrics))
        given = dict(self.units)
        for name, unit in given.items():
            if not isinstance(unit, str):
                raise SettingsError(f"the unit of column {name!r} must be text, got {unit!r}")
        known = {**COLUMN_UNITS, **given}
        units = {c: known[c] for c in self.columns if c in known and c not in _TEXT}
        object.__setattr__(self, "units", units)

    def unit(self, name: str) -> str | None:
        """The unit of one column (``None``: it has none, e.g. a count or text)."""
        if name not in self.columns:
            raise SettingsError(f"no column {name!r}; columns are {', '.join(self.columns)}")
        return self.units.get(name)

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def failed(self) -> list[dict]:
        """The rows whose case failed."""
        return [row for row in self.rows if row.get("status") != "ok"]

    def column(self, name: str) -> np.ndarray:
        """Values of one column over all rows (``nan`` where a row has none)."""
        if name not in self.columns:
            raise SettingsError(f"no column {name!r}; columns are {', '.join(self.columns)}")
        values = [row.get(name) for row in self.rows]
        if all(isinstance(v, int | float) or v is None for v in values):
            return np.array([np.nan if v is None else v for v in values], dtype=float)
        return np.array(values, dtype=object)

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write the table as JSON (``columns``, ``units`` and ``rows``), atomically."""
        return write_json(
            path,
            {"kind": "sweep", "columns": list(self.columns), "units": dict(self.units),
             "rows": list(self.rows)},
        )  # fmt: skip

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> SweepTable:
        """Read a table written by :meth:`to_json` (a file without ``units`` reads too)."""
        document = read_json(path)
        return cls(
            rows=tuple(document["rows"]), columns=tuple(document["columns"]),
            units=document.get("units") or {},
        )  # fmt: skip

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the table as CSV (one header line, empty cells where a row has no value)."""
        with atomic_write(path, "w") as file:
            writer = csv.DictWriter(file, fieldnames=list(self.columns), lineterminator="\n")
            writer.writeheader()
            for row in self.rows:
                writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
        return Path(path)

    def to_pandas(self):
        """The table as a :class:`pandas.DataFrame`, one row per case, in column order.

        A failed case has ``NaN`` metrics; ``index`` is the frame's index;
        ``attrs["units"]`` holds :attr:`units` (and ``attrs["units_prismatic"]`` the
        prismatic alternatives), as a result's ``to_pandas`` does. Needs pandas (the
        ``data`` extra).

        Raises:
            MissingDependencyError: pandas is not installed.
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise MissingDependencyError(
                "SweepTable.to_pandas needs pandas, which is not installed: "
                "pip install 'lumptrack[data]'"
            ) from exc
        frame = pd.DataFrame(
            [{c: row.get(c) for c in self.columns} for row in self.rows],
            columns=list(self.columns),
        )
        for c in self.columns:
            if c in _STATUS or c in ("robot",):
                continue
            values = frame[c]
            if values.map(lambda v: v is None or isinstance(v, int | float)).all():
                frame[c] = pd.to_numeric(values.astype(object).where(values.notna(), np.nan))
        frame = frame.set_index("index")
        frame.attrs["units"] = dict(self.units)
        frame.attrs["units_prismatic"] = self._prismatic_units()
        return frame

    def _prismatic_units(self) -> dict[str, str]:
        return {
            c: COLUMN_UNITS_PRISMATIC[c]
            for c in self.units
            if c in COLUMN_UNITS_PRISMATIC and self.units[c] == COLUMN_UNITS[c]
        }

    def to_xarray(self):
        """The table as an :class:`xarray.Dataset` on a ``case`` dimension (``data`` extra).

        One variable per column but ``index``; a numeric column with a unit carries it as
        its ``units`` attribute (and ``units_prismatic`` for a joint-space metric), so
        pint and CF tools read it; failed cases hold ``NaN``.

        Raises:
            MissingDependencyError: xarray is not installed.
        """
        try:
            import xarray as xr
        except ImportError as exc:
            raise MissingDependencyError(
                "SweepTable.to_xarray needs xarray, which is not installed: "
                "pip install 'lumptrack[data]'"
            ) from exc
        prismatic = self._prismatic_units()
        data_vars = {}
        for c in self.columns:
            if c == "index":
                continue
            values = self.column(c)
            if values.dtype == object:
                values = np.array(["" if v is None else str(v) for v in values], dtype=str)
            attrs = {"units": self.units[c]} if c in self.units else {}
            if c in prismatic:
                attrs["units_prismatic"] = prismatic[c]
            data_vars[c] = (("case",), values, attrs)
        index = self.column("index") if self.rows else np.zeros(0)
        return xr.Dataset(
            data_vars, coords={"case": ("case", index.astype(int), {"long_name": "case index"})},
            attrs={"Conventions": "CF-1.10", "kind": "sweep"},
        )  # fmt: skip

    def to_markdown(self, columns: Sequence[str] | None = None, *, digits: int = 4) -> str:
        """A Markdown table of some columns (default all but ``error``), units in the header."""
        columns = [c for c in self.columns if c != "error"] if columns is None else list(columns)
        for c in columns:
            if c not in self.columns:
                raise SettingsError(f"no column {c!r}; columns are {', '.join(self.columns)}")

        def cell(v):
            if v is None:
                return ""
            if isinstance(v, float):
                return f"{v:.{digits}g}"
            return str(v)

        heads = [f"{c} [{self.units[c]}]" if c in self.units else c for c in columns]
        lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(columns)]
        lines += ["| " + " | ".join(cell(row.get(c)) for c in columns) + " |" for row in self.rows]
        return "\n".join(lines)
