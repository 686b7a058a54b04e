"""Monte Carlo campaigns: many seeded fast simulations, run in parallel, aggregated.

A campaign runs one *run function* (`run(seed) -> dict`, the `medportd sim --json` object; in
production a `SimulationRun`, in tests anything picklable) for the seeds S, S+1, ..., S+N-1, on
one of two executors:

- local processes (`run_local`): a `ProcessPoolExecutor` over `forkserver` (else `spawn`)
  workers; each worker receives the run function once, at start-up, and then runs seed after
  seed (one `import` of the simulator per worker, not per run);
- a Dask distributed cluster (`run_dask`, `--scheduler ADDRESS`, the optional `[cluster]`
  extra): the run function is scattered to every worker once, each seed is one task submitted
  with `retries=`, and a worker lost mid-campaign only costs its runs a retry (the scheduler
  reschedules the tasks it held; a task that raised is retried `retries` times).

Each worker keeps only what the aggregate needs of a run (`slim`), so a campaign of 10^5 runs
does not hold 10^5 full reports. The aggregate (`summarize`, the `--json` object) sorts by seed
and uses only order statistics and counts: the same seeds give the same JSON whatever ran them
and in whatever order the results came back.

Tracking error over a campaign: each run reports its own SYNC percentiles (`{p50, p99, max}` per
axis); the campaign's `p50` is the median of the per-run p50s, its `p99` the 99th percentile of
the per-run p99s, its `max` the largest per-run max. A run that never reached SYNC reports none
and is left out. The same rule applies to the yaw error in `details`. This is a statement about
runs ("99 % of the runs kept 99 % of their SYNC samples within p99"), not the pooled p99 of
all samples, which would need every run's samples (percentiles do not merge); `max` is exact.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import signal
import sys
import time
import uuid
from collections import Counter
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, TextIO

import numpy as np

from medportd.config import Config
from medportd.errors import MedportError

OUTCOMES = ("caught", "missed", "aborted", "timeout")
AXES = ("x", "y", "z")
# The two-sided 95 % normal quantile, Phi^-1(0.975).
Z95 = 1.959963984540054
# What a worker keeps of a run's report (the rest stays in the worker).
SLIM_KEYS = ("outcome", "abort_reason", "catch_time_s", "max_force_n", "tracking_error_mm",
             "yaw_error_deg", "lag_ms", "lag_estimate_ms", "lag_sigma_ms", "capture_delta")

RunFunction = Callable[[int], dict]


class CampaignError(MedportError):
    """A campaign could not run: a run raised, a worker died, the scheduler is unreachable."""


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (no continuity correction).

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n
    successes, which is where a catch campaign lives (Newcombe 1998, method 3)."""
    if trials <= 0:
        raise ValueError("the Wilson interval needs at least one trial")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be 0..{trials}, got {successes}")
    p = successes / trials
    z2 = z * z
    denominator = 1.0 + z2 / trials
    centre = (p + z2 / (2 * trials)) / denominator
    half = z / denominator * math.sqrt(p * (1.0 - p) / trials + z2 / (4 * trials * trials))
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class SimulationRun:
    """The production run function: one fast `simulate()` of `config` for a seed. The
    daemon's operator log (phase changes, aborts) is silenced below ERROR during the run: a
    campaign reports every run's outcome and abort reason itself, and hundreds of runs' log
    lines would bury the progress bar."""
    config: Config
    method: str = "predictive"
    seconds: float | None = None

    def __call__(self, seed: int) -> dict:
        from medportd.sim.world import simulate
        logger = logging.getLogger("medportd")
        level = logger.level
        logger.setLevel(logging.ERROR)
        try:
            return simulate(self.config, seed=seed, method=self.method, seconds=self.seconds,
                            fast=True)
        finally:
            logger.setLevel(level)


def slim(result: dict) -> dict:
    """The part of one run's report that the aggregate uses."""
    if result.get("outcome") not in OUTCOMES:
        raise CampaignError(f"a run reported the outcome {result.get('outcome')!r} "
                            f"(expected one of {', '.join(OUTCOMES)})")
    return {key: result.get(key) for key in SLIM_KEYS}


def campaign_seeds(first_seed: int, runs: int) -> list[int]:
    return list(range(first_seed, first_seed + runs))


# ---- aggregation ------------------------------------------------------------------------------

def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else None


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


def _merge_percentiles(per_run: Iterable[dict | None], digits: int) -> dict:
    """{p50, p99, max} over runs from each run's own {p50, p99, max} (module docstring)."""
    rows = [row for row in per_run if row]
    return {"p50": _round(_percentile([r["p50"] for r in rows], 50), digits),
            "p99": _round(_percentile([r["p99"] for r in rows], 99), digits),
            "max": _round(max((r["max"] for r in rows), default=None), digits)}


def summarize(records: Mapping[int, dict]) -> dict:
    """The campaign's `--json` object from {seed: slim(report)}. Order-independent."""
    seeds = sorted(records)
    if not seeds:
        raise CampaignError("a campaign needs at least one run")
    rows = [records[seed] for seed in seeds]
    counts = Counter(row["outcome"] for row in rows)
    runs, caught = len(rows), counts["caught"]
    lo, hi = wilson_interval(caught, runs)
    reasons = Counter(row["abort_reason"] for row in rows if row.get("abort_reason"))
    catch_times = [row["catch_time_s"] for row in rows
                   if row["outcome"] == "caught" and row.get("catch_time_s") is not None]
    tracking = [row.get("tracking_error_mm") or {} for row in rows]
    return {
        "runs": runs,
        "caught": caught,
        "missed": counts["missed"],
        "aborted": counts["aborted"],
        "timeout": counts["timeout"],
        "success_rate": round(caught / runs, 6),
        "success_ci95": [round(lo, 6), round(hi, 6)],
        "abort_reasons": dict(sorted(reasons.items())),
        "tracking_error_mm": {axis: _merge_percentiles((t.get(axis) for t in tracking), 3)
                              for axis in AXES},
        "catch_time_s": {"p50": _round(_percentile(catch_times, 50), 4),
                         "p99": _round(_percentile(catch_times, 99), 4)},
        "seeds": [seed for seed, row in zip(seeds, rows) if row["outcome"] != "caught"],
    }


def details(records: Mapping[int, dict]) -> dict:
    """Figures beyond the `--json` contract, for the readable report and the benchmark:
    yaw error (merged like the tracking error), lag {p50, p99, max} over the runs' lags and
    `runs`, how many runs determined one (`medportd sim` reports none when its standard error
    is above 2 ms: sim/report.py), the lag pooled over every run that fitted one
    (`lag_pooled_ms`, below), the
    largest force, and the pose error where the jaws met the fuselage (`capture_delta`, TCP
    minus catch point, gripper frame) over the runs that closed the jaws: the largest |x|, |y|
    and the range of z [mm] (null when no run closed them)."""
    rows = [records[seed] for seed in sorted(records)]
    lags = [row["lag_ms"] for row in rows if row.get("lag_ms") is not None]
    forces = [row["max_force_n"] for row in rows if row.get("max_force_n") is not None]
    captures = [row["capture_delta"] for row in rows if row.get("capture_delta")]
    return {
        "yaw_error_deg": _merge_percentiles((row.get("yaw_error_deg") for row in rows), 3),
        "lag_ms": {"p50": _round(_percentile(lags, 50), 2),
                   "p99": _round(_percentile(lags, 99), 2),
                   "max": _round(max(lags, default=None), 2),
                   "runs": len(lags)},
        "lag_pooled_ms": pooled_lag(rows),
        "max_force_n": _round(max(forces, default=None), 2),
        "capture_mm": {
            "closed": len(captures),
            "x_abs_max": _round(max((abs(c["x_mm"]) for c in captures), default=None), 3),
            "y_abs_max": _round(max((abs(c["y_mm"]) for c in captures), default=None), 3),
            "z_min": _round(min((c["z_mm"] for c in captures), default=None), 3),
            "z_max": _round(max((c["z_mm"] for c in captures), default=None), 3)},
    }


def pooled_lag(rows: list[dict]) -> dict:
    """The TCP-behind-aircraft delay common to the runs: the inverse-variance weighted mean of
    the runs' fits (`lag_estimate_ms`, weight 1 / `lag_sigma_ms`^2) and its standard error,
    scaled up by sqrt(chi^2 / (n - 1)) when the runs scatter more than their errors say (the
    delay is then not quite common to them: `chi2_dof` > 1). A run's lag is mostly undetermined
    on its own (0.5-1 s of SYNC and CAPTURE); pooled, n runs shrink the error by about sqrt(n).
    {estimate, sigma, chi2_dof, runs}, null figures without runs."""
    fits = [(row["lag_estimate_ms"], row["lag_sigma_ms"]) for row in rows
            if row.get("lag_estimate_ms") is not None and row.get("lag_sigma_ms")]
    if not fits:
        return {"estimate": None, "sigma": None, "chi2_dof": None, "runs": 0}
    weights = [1.0 / (sigma * sigma) for _, sigma in fits]
    total = sum(weights)
    estimate = sum(w * lag for w, (lag, _) in zip(weights, fits)) / total
    sigma = total ** -0.5
    chi2_dof = None
    if len(fits) > 1:
        chi2_dof = sum(w * (lag - estimate) ** 2 for w, (lag, _) in zip(weights, fits)) \
            / (len(fits) - 1)
        sigma *= max(1.0, chi2_dof) ** 0.5
    return {"estimate": _round(estimate, 2), "sigma": _round(sigma, 2),
            "chi2_dof": _round(chi2_dof, 2), "runs": len(fits)}


# ---- progress ---------------------------------------------------------------------------------

class ProgressBar:
    """Runs done, by outcome, on a stream (stderr). On a terminal one line redrawn in place (at
    most 10 times a second, and at the end); elsewhere (a log, a pipe) one line per 10 % and
    at least one a minute."""

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 30):
        self.total = total
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.done = 0
        self.counts: Counter = Counter()
        self._started = time.monotonic()
        self._drawn = self._started if not self.tty else -math.inf
        self._next_tenth = 1

    def update(self, seed: int, record: dict) -> None:
        self.done += 1
        self.counts[record["outcome"]] += 1
        now = time.monotonic()
        if self.tty:
            if self.done == self.total or now - self._drawn >= 0.1:
                self._drawn = now
                self.stream.write("\r" + self._line(now))
                self.stream.flush()
        elif self.done * 10 >= self._next_tenth * self.total or now - self._drawn >= 60.0:
            while self.done * 10 >= self._next_tenth * self.total:
                self._next_tenth += 1
            self._drawn = now
            self.stream.write(self._line(now) + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()

    def _line(self, now: float) -> str:
        filled = self.width * self.done // max(self.total, 1)
        elapsed = now - self._started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        outcomes = " ".join(f"{k} {self.counts[k]}" for k in OUTCOMES if self.counts[k])
        return (f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total}  "
                f"{outcomes}  {rate:.2f} runs/s  eta {eta:.0f} s")


# ---- executors --------------------------------------------------------------------------------

_worker_run: RunFunction | None = None


def _install(run: RunFunction) -> None:
    """Worker start-up: keep the run function; leave Ctrl-C to the parent (which cancels what
    is queued and waits for the runs under way), so a worker never dies mid-run of it."""
    global _worker_run
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_run = run


def _run_installed(seed: int) -> dict:
    return slim(_worker_run(seed))


def _run_given(run: RunFunction, seed: int) -> dict:
    return slim(run(seed))


def _collect(records: dict[int, dict], seed: int, result: Callable[[], dict],
             on_result: Callable[[int, dict], None] | None) -> None:
    """records[seed] = result(), then on_result; a run that raised (or a worker that died)
    becomes one CampaignError naming the seed."""
    try:
        records[seed] = result()
    except CampaignError:
        raise
    except BrokenProcessPool as exc:
        raise CampaignError(f"a worker process died while running seed {seed} ({exc})") from exc
    except Exception as exc:
        raise CampaignError(f"the run with seed {seed} failed: {type(exc).__name__}: {exc} "
                            f"(reproduce it with `medportd sim --fast --seed {seed}` and the "
                            f"same options)") from exc
    if on_result:
        on_result(seed, records[seed])


def _mp_context():
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def run_local(run: RunFunction, seeds: list[int], jobs: int,
              on_result: Callable[[int, dict], None] | None = None) -> dict[int, dict]:
    """Run every seed on `jobs` worker processes (jobs 1: in this process). Returns
    {seed: slim(report)}. Raises CampaignError naming the seed when a run raises."""
    records: dict[int, dict] = {}
    if jobs == 1:
        for seed in seeds:
            _collect(records, seed, lambda: _run_given(run, seed), on_result)
        return records
    executor = ProcessPoolExecutor(max_workers=jobs, mp_context=_mp_context(),
                                   initializer=_install, initargs=(run,))
    try:
        pending = {executor.submit(_run_installed, seed): seed for seed in seeds}
        while pending:
            done, _ = wait(pending, return_when=FIRST_EXCEPTION)
            for future in sorted(done, key=pending.get):
                _collect(records, pending.pop(future), future.result, on_result)
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    return records


def connect_scheduler(address: str, timeout_s: float = 10.0):
    """A Dask `Client` on the scheduler at `address`; CampaignError when Dask is not installed
    or the scheduler does not answer within `timeout_s`."""
    try:
        from distributed import Client
    except ImportError:
        raise CampaignError("--scheduler needs Dask distributed: pip install "
                            "'medportd[cluster]'") from None
    try:
        return Client(address, timeout=f"{timeout_s}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise CampaignError(f"--scheduler {address}: cannot reach the Dask scheduler: "
                            f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                            ) from None


def run_dask(run: RunFunction, seeds: list[int], client,
             on_result: Callable[[int, dict], None] | None = None,
             retries: int = 3) -> dict[int, dict]:
    """Run every seed as one task on the Dask cluster behind `client`. Returns
    {seed: slim(report)}. A task that raises is retried `retries` times; a worker that dies
    has its tasks rescheduled by the scheduler (up to its `allowed-failures`)."""
    from distributed import as_completed

    records: dict[int, dict] = {}
    [shared_run] = client.scatter([run], broadcast=True, hash=False)
    campaign_id = uuid.uuid4().hex[:12]
    futures = {client.submit(_run_given, shared_run, seed, retries=retries, pure=False,
                             key=f"medportd-run-{campaign_id}-{seed}"): seed
               for seed in seeds}
    try:
        for future in as_completed(list(futures), loop=client.loop):
            _collect(records, futures[future], future.result, on_result)
    finally:
        client.cancel(list(futures))
    return records


def run_campaign(run: RunFunction, seeds: list[int], *, jobs: int = 1,
                 scheduler: str | None = None, progress: bool | TextIO = True,
                 connect_timeout_s: float = 10.0) -> dict[int, dict]:
    """Run `run` for every seed, locally on `jobs` processes or on the Dask scheduler at
    `scheduler`, with a progress bar on stderr (or the given stream; False: none).
    Returns {seed: slim(report)} for `summarize`."""
    if not seeds:
        raise CampaignError("a campaign needs at least one run")
    if jobs < 1:
        raise CampaignError(f"jobs must be at least 1, got {jobs}")
    bar = None
    if progress:
        bar = ProgressBar(len(seeds), None if progress is True else progress)
    on_result = bar.update if bar else None
    try:
        if scheduler is None:
            return run_local(run, seeds, jobs, on_result)
        client = connect_scheduler(scheduler, connect_timeout_s)
        try:
            return run_dask(run, seeds, client, on_result)
        finally:
            client.close()
    finally:
        if bar:
            bar.close()
