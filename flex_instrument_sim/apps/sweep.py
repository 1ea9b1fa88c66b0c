"""The sweep engine: cases, each a validated scenario, run as tasks on Dask distributed, each into
its own folder (timeseries.csv, the figures and summary.json, as `simulate` writes them).

`sweep`, `study paper` and `identify` submit their runs here: `run_cases` on a client of
`dask_client` (an embedded LocalCluster, or a scheduler's address), or on a LocalCluster of its
own. A case whose folder already holds its complete summary.json (the same case: scenario name,
overrides, until_s) is not run again; a case that raises is an outcome with its error, and the
others go on. Without a folder (out=None, as `identify` runs its evaluations) nothing is written
and every case runs.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
import re
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Optional, Sequence

from distributed import Client, LocalCluster, as_completed, get_worker

from ..analysis.run_outputs import summarise, write_run
from ..core.config import DEFAULT_SCENARIO, Scenario, load_scenario, value_text
from ..core.simulation import TimeSeries, run_scenario
from .errors import SweepError

#: How long to try to reach a scheduler given by address (s).
CONNECT_TIMEOUT_S = 10.0
#: The longest case id spelled out from its overrides; a longer one is cut and hashed.
MAX_ID_LENGTH = 96


@dataclass(frozen=True)
class Case:
    """One run: its folder's name, its validated scenario, the overrides that made it from its
    base (dotted key -> value, as a sweep file names them: the columns of results.csv) and where
    to cut it short (simulated s; None: the whole drive profile)."""

    case_id: str
    scenario: Scenario
    overrides: Mapping[str, Any] = field(default_factory=dict)
    until_s: Optional[float] = None

    def __post_init__(self) -> None:
        if self.case_id in ("", ".", "..") or re.search(r"[/\\\0]", self.case_id):
            raise ValueError(f"case id {self.case_id!r} cannot name a folder")

    def record(self) -> dict:
        """What summary.json keeps of the case ("case"), to know it again when resuming."""
        return {"id": self.case_id, "scenario": self.scenario.name, "overrides": dict(self.overrides),
                "until_s": self.until_s}


@dataclass(frozen=True)
class CaseOutcome:
    """What became of a case: the address of the Dask worker that ran it and the wall time of its
    simulation (s) (None if it never ran on one), its summary (summary.json's content; None if it
    failed), its error ("Type: message"; None if it ran), whether it was found complete in its
    folder and not run again, and its time series (when asked for, and it ran)."""

    case: Case
    worker: Optional[str]
    wall_time_s: Optional[float]
    summary: Optional[dict] = None
    error: Optional[str] = None
    skipped: bool = False
    series: Optional[TimeSeries] = None


def case_id_for(overrides: Mapping[str, Any]) -> str:
    """A short, stable folder name from (at least one) override, keys sorted:
    `friction.mu=0.3__instrument.material=nylon`. Where a character other than letters, digits
    and `._=+-` had to become `-`, or past MAX_ID_LENGTH characters, a hash of the whole follows."""
    text = "__".join(f"{key}={value_text(overrides[key])}" for key in sorted(overrides))
    safe = re.sub(r"[^A-Za-z0-9._=+-]+", "-", text)
    if safe == text and len(text) <= MAX_ID_LENGTH:
        return text
    return f"{safe[:MAX_ID_LENGTH - 11].rstrip('-')}-{hashlib.sha1(text.encode()).hexdigest()[:10]}"


@contextmanager
def dask_client(scheduler: Optional[str] = None, workers: Optional[int] = None) -> Iterator[Client]:
    """A Dask client of the scheduler at `scheduler` (tcp://HOST:PORT), or else of an embedded
    LocalCluster of `workers` processes (default: the CPU count) of one thread each, on 127.0.0.1
    without a dashboard; the embedded cluster is closed on leaving."""
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, ValueError) as error:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler!r}: {error}") from None
        with client:
            yield client
        return
    with LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR,
                      # its HTTP endpoints (health, metrics) on a free port: 8787 may be another's
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster:
        with Client(cluster) as client:
            yield client


def run_cases(
    cases: Sequence[Case],
    out: Optional[Path],
    client: Optional[Client] = None,
    *,
    scheduler: Optional[str] = None,
    workers: Optional[int] = None,
    resume: bool = True,
    keep_series: bool = False,
    progress: Optional[Callable[[CaseOutcome], None]] = None,
) -> list[CaseOutcome]:
    """Run each case into out/<case_id>/ as a task on `client`; without one, on `dask_client(scheduler,
    workers)` (at most one worker per case to run), connected only if a case is left to run.
    `out` must be at the same path on the workers (the same machine, or a shared file system);
    out=None: no folders (each outcome's summary is summary.json's content, not written) and no
    resuming. With resume, a case whose folder holds its complete summary.json is not run again
    (its outcome is skipped, with the worker and wall time stored there). keep_series: the
    outcomes of the cases run carry their time series. progress(outcome) after each case, the
    skipped first. Returns the outcomes in the order of cases."""
    seen: set[str] = set()
    for case in cases:
        if case.case_id in seen:
            raise ValueError(f"case id {case.case_id!r} is given twice")
        seen.add(case.case_id)
    out = None if out is None else Path(out).resolve()
    outcomes: dict[str, CaseOutcome] = {}
    pending: list[Case] = []
    for case in cases:
        summary = _complete(case, out / case.case_id) if resume and out is not None else None
        if summary is None:
            pending.append(case)
            continue
        outcomes[case.case_id] = CaseOutcome(case, summary["worker"], summary["wall_time_s"], summary, skipped=True)
        if progress is not None:
            progress(outcomes[case.case_id])
    if pending and client is not None:
        outcomes.update(_submit(client, pending, out, keep_series, progress))
    elif pending:
        count = None if scheduler is not None else min(workers or os.cpu_count() or 1, len(pending))
        with dask_client(scheduler, count) as own:
            outcomes.update(_submit(own, pending, out, keep_series, progress))
    return [outcomes[case.case_id] for case in cases]


def _complete(case: Case, folder: Path) -> Optional[dict]:
    """The case's summary if its folder holds it whole, for this very case; None: run it."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(summary, dict) or "worker" not in summary or "wall_time_s" not in summary:
        return None
    return summary if summary.get("case") == json.loads(json.dumps(case.record())) else None


def _submit(client: Client, cases: Sequence[Case], out: Optional[Path], keep_series: bool,
            progress: Optional[Callable[[CaseOutcome], None]]) -> dict[str, CaseOutcome]:
    futures = {client.submit(_run_case, case, None if out is None else str(out / case.case_id), keep_series,
                             key=f"case-{case.case_id}-{uuid.uuid4().hex[:8]}"): case for case in cases}
    outcomes: dict[str, CaseOutcome] = {}
    for future in as_completed(futures):
        case = futures[future]
        try:
            worker, wall, summary, error, series = future.result()
            outcome = CaseOutcome(case, worker, wall, summary, error, series=series)
        except Exception as error:  # the task never finished on a worker (say, the worker died)
            outcome = CaseOutcome(case, None, None, error=f"{type(error).__name__}: {error}")
        outcomes[case.case_id] = outcome
        if progress is not None:
            progress(outcome)
    return outcomes


def _run_case(case: Case, folder: Optional[str], keep_series: bool
              ) -> tuple[str, float, Optional[dict], Optional[str], Optional[TimeSeries]]:
    """On a worker: run the case into folder (None: nowhere). (worker address, wall s, summary,
    error, series)."""
    worker = get_worker().address
    _load_kernels()
    if folder is not None:  # incomplete until this run has written it again
        (Path(folder) / "summary.json").unlink(missing_ok=True)
    started = time.perf_counter()
    wall: Optional[float] = None
    try:
        series = run_scenario(case.scenario, until_s=case.until_s)
        wall = time.perf_counter() - started
        simulated = float(series["time_s"][-1])
        extra = {"wall_time_s": wall, "real_time_factor": simulated / wall, "worker": worker, "case": case.record()}
        summary = ({**summarise(case.scenario, series), **extra} if folder is None
                   else write_run(case.scenario, series, Path(folder), extra))
    except Exception as error:  # StepFailure or anything else: an outcome, the other cases go on
        spent = time.perf_counter() - started if wall is None else wall
        return worker, spent, None, f"{type(error).__name__}: {error}", None
    return worker, wall, summary, None, series if keep_series else None


@functools.cache
def _load_kernels() -> None:
    """Once per worker process: two steps of the default scenario, so that loading (or, with a
    cold numba cache, compiling) the kernels is not counted in the first case's wall time."""
    run_scenario(load_scenario(DEFAULT_SCENARIO), until_s=0.002)
