"""Campaigns (medportd.sim.campaign): the Wilson interval, the aggregate, the executors.

The executors are exercised with an injected run function (`FakeRun`: a deterministic report
per seed, shaped like `medportd sim --json`), so these tests check the campaign machinery on its
own; tests/test_campaign_sim.py runs it with the real simulator.
"""

from __future__ import annotations

import io
import json
import os
import random
import signal
import time

import numpy as np
import pytest

from medportd.sim import campaign
from medportd.sim.campaign import CampaignError, summarize, wilson_interval

SUMMARY_FIELDS = ["runs", "caught", "missed", "aborted", "timeout", "success_rate",
                  "success_ci95", "abort_reasons", "tracking_error_mm", "catch_time_s", "seeds"]


# ---- Wilson interval --------------------------------------------------------------------------

# Newcombe (1998), "Two-sided confidence intervals for the single proportion: comparison of
# seven methods", Statistics in Medicine 17, Table II, method 3 (Wilson score, no continuity
# correction).
NEWCOMBE = [((81, 263), (0.2553, 0.3662)), ((15, 148), (0.0624, 0.1605)),
            ((0, 20), (0.0000, 0.1611)), ((1, 29), (0.0061, 0.1718))]


@pytest.mark.parametrize(("counts", "expected"), NEWCOMBE)
def test_wilson_interval_matches_newcombes_published_values(counts, expected):
    lo, hi = wilson_interval(*counts)
    assert (round(lo, 4), round(hi, 4)) == expected


def test_wilson_interval_at_all_successes_is_closed_at_one_and_below_it_is_not():
    assert wilson_interval(200, 200)[1] == 1.0
    lo, hi = wilson_interval(200, 200)
    # n / (n + z^2) is the lower bound at n of n
    assert lo == pytest.approx(200 / (200 + campaign.Z95 ** 2))
    lo, hi = wilson_interval(198, 200)
    assert 0.96 < lo < 0.99 < hi < 1.0


def test_wilson_interval_refuses_no_trials_and_impossible_counts():
    with pytest.raises(ValueError):
        wilson_interval(0, 0)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


# ---- an injected run function -----------------------------------------------------------------

def _percentiles(rng, scale):
    p50 = float(rng.uniform(0.2, 1.0) * scale)
    p99 = p50 * float(rng.uniform(2.0, 4.0))
    return {"p50": round(p50, 3), "p99": round(p99, 3), "max": round(p99 * 1.3, 3)}


class FakeRun:
    """A deterministic report per seed, shaped like `medportd sim --json` (picklable, so the
    local and Dask executors can ship it). `delay_s` makes each run take that long."""

    def __init__(self, delay_s: float = 0.0, fail_seed: int | None = None):
        self.delay_s = delay_s
        self.fail_seed = fail_seed

    def __call__(self, seed: int) -> dict:
        if seed == self.fail_seed:
            raise RuntimeError("the simulated controller fell over")
        if self.delay_s:
            time.sleep(self.delay_s)
        rng = np.random.default_rng(seed)
        draw = rng.random()
        outcome = ("caught" if draw < 0.8 else "aborted" if draw < 0.9 else
                   "missed" if draw < 0.95 else "timeout")
        reason = (["tracking lost", "robot link lost"][int(rng.integers(2))]
                  if outcome == "aborted" else None)
        synced = outcome != "timeout"
        return {
            "outcome": outcome, "abort_reason": reason,
            "catch_time_s": round(float(rng.uniform(6, 12)), 3) if outcome == "caught" else None,
            "max_force_n": round(float(rng.uniform(0, 40)), 2),
            "tracking_error_mm": ({axis: _percentiles(rng, s) for axis, s in
                                   (("x", 8.0), ("y", 3.0), ("z", 5.0))} if synced else None),
            "yaw_error_deg": _percentiles(rng, 1.0) if synced else None,
            "lag_ms": round(float(rng.uniform(0, 6)), 2) if synced else None,
            "capture_delta": ({"x_mm": round(float(rng.normal(0, 10)), 3),
                               "y_mm": round(float(rng.normal(0, 4)), 3),
                               "z_mm": round(float(rng.uniform(-40, -5)), 3),
                               "roll_deg": 0.5, "pitch_deg": 0.2, "yaw_deg": 1.0}
                              if outcome in ("caught", "missed") else None),
            "tick": {"compute_us": {"p50": 300.0}, "overruns": 0}, "gc_collections": 0,
        }


def _records(seeds, run=None):
    run = run or FakeRun()
    return {seed: campaign.slim(run(seed)) for seed in seeds}


# ---- aggregation ------------------------------------------------------------------------------

def _row(outcome, reason=None, catch_time=None, y=None):
    tracking = None if y is None else {axis: {"p50": y[0], "p99": y[1], "max": y[2]}
                                       for axis in "xyz"}
    return {"outcome": outcome, "abort_reason": reason, "catch_time_s": catch_time,
            "max_force_n": 1.0, "tracking_error_mm": tracking, "yaw_error_deg": None,
            "lag_ms": None, "capture_delta": None}


def test_summary_counts_outcomes_reasons_and_names_the_seeds_not_caught():
    records = {
        10: _row("caught", catch_time=8.0, y=(1.0, 4.0, 5.0)),
        11: _row("aborted", "tracking lost", y=(2.0, 6.0, 9.0)),
        12: _row("caught", catch_time=9.0, y=(3.0, 8.0, 12.0)),
        13: _row("missed", "jaws closed outside the tolerances", y=(4.0, 10.0, 30.0)),
        14: _row("aborted", "tracking lost"),                 # never reached SYNC
        15: _row("timeout"),
    }
    summary = summarize(records)
    assert list(summary) == SUMMARY_FIELDS
    assert (summary["runs"], summary["caught"], summary["missed"], summary["aborted"],
            summary["timeout"]) == (6, 2, 1, 2, 1)
    assert summary["success_rate"] == round(2 / 6, 6)
    assert summary["success_ci95"] == [round(v, 6) for v in wilson_interval(2, 6)]
    assert summary["abort_reasons"] == {"jaws closed outside the tolerances": 1,
                                        "tracking lost": 2}
    assert summary["seeds"] == [11, 13, 14, 15]
    # median of the per-run p50s, p99 of the per-run p99s, max of the maxima; runs without
    # SYNC figures are left out
    y = summary["tracking_error_mm"]["y"]
    assert y["p50"] == 2.5
    assert y["p99"] == round(float(np.percentile([4.0, 6.0, 8.0, 10.0], 99)), 3)
    assert y["max"] == 30.0
    assert summary["catch_time_s"] == {"p50": 8.5, "p99": round(8.0 + 0.99, 4)}


def test_summary_of_runs_that_never_synchronised_has_null_figures():
    summary = summarize({1: _row("timeout"), 2: _row("aborted", "robot link lost")})
    assert summary["tracking_error_mm"]["x"] == {"p50": None, "p99": None, "max": None}
    assert summary["catch_time_s"] == {"p50": None, "p99": None}
    assert summary["success_rate"] == 0.0 and summary["success_ci95"][0] == 0.0


def test_summary_does_not_depend_on_the_order_the_results_came_back():
    records = _records(range(100, 160))
    shuffled = list(records.items())
    random.Random(4).shuffle(shuffled)
    assert json.dumps(summarize(dict(shuffled))) == json.dumps(summarize(records))


def test_a_report_with_an_unknown_outcome_is_refused():
    with pytest.raises(CampaignError, match="outcome 'crashed'"):
        campaign.slim({"outcome": "crashed"})


def test_an_empty_campaign_is_refused():
    with pytest.raises(CampaignError):
        summarize({})
    with pytest.raises(CampaignError):
        campaign.run_campaign(FakeRun(), [], progress=False)


def test_details_aggregate_yaw_lag_and_force():
    records = _records(range(1, 41))
    extra = campaign.details(records)
    lags = [r["lag_ms"] for r in records.values() if r["lag_ms"] is not None]
    assert extra["lag_ms"]["max"] == max(lags)
    assert extra["lag_ms"]["runs"] == len(lags) < len(records)
    assert extra["max_force_n"] == max(r["max_force_n"] for r in records.values())
    assert extra["yaw_error_deg"]["max"] == max(r["yaw_error_deg"]["max"]
                                                for r in records.values() if r["yaw_error_deg"])
    closed = [r["capture_delta"] for r in records.values() if r["capture_delta"]]
    assert extra["capture_mm"]["closed"] == len(closed) > 0
    assert extra["capture_mm"]["z_min"] == min(c["z_mm"] for c in closed)
    assert extra["capture_mm"]["y_abs_max"] == max(abs(c["y_mm"]) for c in closed)


# ---- local executor ---------------------------------------------------------------------------

def test_local_processes_give_the_same_records_as_one_process():
    seeds = campaign.campaign_seeds(7, 24)
    one = campaign.run_campaign(FakeRun(), seeds, jobs=1, progress=False)
    two = campaign.run_campaign(FakeRun(), seeds, jobs=2, progress=False)
    assert sorted(one) == sorted(two) == seeds
    assert json.dumps(summarize(one)) == json.dumps(summarize(two))


def test_workers_receive_the_run_function_once_and_run_many_seeds():
    seeds = campaign.campaign_seeds(1, 12)
    pids = campaign.run_campaign(WorkerPid(), seeds, jobs=2, progress=False)
    workers = {record["abort_reason"] for record in pids.values()}
    assert len(workers) <= 2 and os.getpid() not in workers


class WorkerPid:
    """Reports the pid of the process that ran it (in abort_reason, a free text field)."""

    def __call__(self, seed):
        time.sleep(0.01)
        return {"outcome": "caught", "abort_reason": os.getpid()}


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_run_that_raises_fails_the_campaign_naming_its_seed(jobs):
    with pytest.raises(CampaignError, match=r"seed 5 failed: RuntimeError: the simulated "
                                            r"controller fell over.*--seed 5"):
        campaign.run_campaign(FakeRun(fail_seed=5), campaign.campaign_seeds(1, 8), jobs=jobs,
                              progress=False)


def test_jobs_below_one_are_refused():
    with pytest.raises(CampaignError, match="jobs must be at least 1"):
        campaign.run_campaign(FakeRun(), [1], jobs=0, progress=False)


# ---- progress bar -----------------------------------------------------------------------------

class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_off_a_terminal_is_one_line_per_tenth():
    stream = io.StringIO()
    campaign.run_campaign(FakeRun(), campaign.campaign_seeds(1, 25), progress=stream)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in stream.getvalue()
    assert lines[-1].startswith("[" + "#" * 30 + "] 25/25")


def test_progress_on_a_terminal_redraws_one_line_and_ends_it():
    stream = Terminal()
    campaign.run_campaign(FakeRun(), campaign.campaign_seeds(1, 5), progress=stream)
    text = stream.getvalue()
    assert text.startswith("\r[") and text.endswith("\n") and text.count("\n") == 1
    assert "5/5" in text.rsplit("\r", 1)[1]


# ---- Dask -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def dask_cluster():
    import distributed
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=50)
    client = distributed.Client(cluster, set_as_default=False)
    try:
        yield cluster, client
    finally:
        client.close()
        cluster.close()


def test_a_dask_local_cluster_gives_the_same_json_as_local_processes(dask_cluster):
    cluster, _ = dask_cluster
    seeds = campaign.campaign_seeds(3, 30)
    local = campaign.run_campaign(FakeRun(), seeds, jobs=2, progress=False)
    on_dask = campaign.run_campaign(FakeRun(), seeds, scheduler=cluster.scheduler_address,
                                    progress=False)
    assert json.dumps(summarize(on_dask)) == json.dumps(summarize(local))


def test_a_worker_lost_mid_campaign_costs_its_runs_a_retry_not_the_campaign(dask_cluster):
    _, client = dask_cluster
    seeds = campaign.campaign_seeds(50, 16)
    killed = []

    def kill_a_busy_worker(seed, record):
        if killed:
            return
        pids = client.run(os.getpid)
        busy = []
        for _ in range(100):                  # the next task is assigned within moments
            busy = [address for address, keys in client.processing().items() if keys]
            if busy:
                break
            time.sleep(0.02)
        victim = pids[busy[0]]
        os.kill(victim, signal.SIGKILL)
        killed.append(victim)

    records = campaign.run_dask(FakeRun(delay_s=0.25), seeds, client,
                                on_result=kill_a_busy_worker)
    assert killed and killed[0] not in client.run(os.getpid).values()
    assert json.dumps(summarize(records)) == json.dumps(summarize(_records(seeds)))


def test_an_unreachable_scheduler_is_a_one_line_campaign_error():
    import socket
    with socket.socket() as probe:           # a loopback port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(CampaignError, match=f"--scheduler tcp://127.0.0.1:{port}: cannot "
                                            "reach the Dask scheduler") as caught:
        campaign.run_campaign(FakeRun(), [1], scheduler=f"tcp://127.0.0.1:{port}",
                              progress=False, connect_timeout_s=1.0)
    assert "\n" not in str(caught.value)


def test_the_pooled_lag_is_the_inverse_variance_mean_and_grows_its_error_with_the_scatter():
    rows = [{"lag_estimate_ms": 10.0, "lag_sigma_ms": 2.0}, {"lag_estimate_ms": 12.0,
            "lag_sigma_ms": 2.0}, {"lag_estimate_ms": 8.0, "lag_sigma_ms": 4.0},
            {"lag_estimate_ms": None, "lag_sigma_ms": None}, {"lag_ms": None}]
    pooled = campaign.pooled_lag(rows)
    assert pooled["runs"] == 3
    assert pooled["estimate"] == round(6.0 / 0.5625, 2)
    assert pooled["chi2_dof"] == 0.5                  # consistent: the error is not scaled
    assert pooled["sigma"] == round(0.5625 ** -0.5, 2)
    scattered = campaign.pooled_lag([{"lag_estimate_ms": v, "lag_sigma_ms": 1.0}
                                     for v in (0.0, 10.0, -10.0, 20.0)])
    assert scattered["chi2_dof"] > 1
    assert abs(scattered["sigma"] - 0.5 * scattered["chi2_dof"] ** 0.5) < 0.01
    assert campaign.pooled_lag([{"lag_ms": 3.0}]) == {"estimate": None, "sigma": None,
                                                      "chi2_dof": None, "runs": 0}
