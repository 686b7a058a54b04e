"""Campaigns with the real simulator (`medportd.sim.world.simulate`): a few short fast runs.

The aircraft hovers from the start (`sim.aircraft.approach_duration_s=0`) so that a run of a
few simulated seconds reaches SYNC and the aggregate has tracking figures to compare.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import CONFIG_PATH, REPO
from readme_contract import assert_documented
from medportd.sim import campaign
from medportd.sim.scenarios import scenario_config

SECONDS = "3"
SHORT = ["--set", "sim.aircraft.approach_duration_s=0"]


def campaign_cli(*args):
    result = subprocess.run([sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH),
                             "campaign", *SHORT, "--seconds", SECONDS, *args], cwd=REPO,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return result


@pytest.fixture
def short_run(repo_config):
    config = scenario_config(repo_config, "paper", SHORT[1:])
    return campaign.SimulationRun(config, seconds=float(SECONDS))


@pytest.fixture(scope="module")
def local_json():
    return json.loads(campaign_cli("--runs", "2", "--seed", "11", "--jobs", "2",
                                   "--json").stdout)


def test_a_campaign_of_real_runs_reports_every_field(local_json):
    assert local_json["runs"] == 2
    assert sum(local_json[k] for k in ("caught", "missed", "aborted", "timeout")) == 2
    assert local_json["seeds"] == sorted(local_json["seeds"])
    assert set(local_json["seeds"]) <= {11, 12}
    assert local_json["tracking_error_mm"]["y"]["p99"] is not None, "no run reached SYNC"
    assert_documented("medportd campaign", local_json, ("tracking_error_mm",))


def test_one_process_gives_the_same_json_as_two(local_json):
    one = json.loads(campaign_cli("--runs", "2", "--seed", "11", "--jobs", "1",
                                  "--json").stdout)
    assert one == local_json


def test_a_dask_local_cluster_gives_the_same_json_for_real_runs(short_run, local_json):
    from distributed import LocalCluster
    seeds = campaign.campaign_seeds(11, 2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=50) as cluster:
        records = campaign.run_campaign(short_run, seeds, scheduler=cluster.scheduler_address,
                                        progress=False)
    assert campaign.summarize(records) == local_json


def test_the_readable_report_and_the_progress_bar():
    result = campaign_cli("--runs", "1", "--seed", "11", "--jobs", "1", "--seconds", "1")
    assert "campaign: 1 runs, seeds 11..11, scenario paper" in result.stdout
    assert "95 % Wilson interval" in result.stdout
    # stderr is not a terminal here: one progress line per tenth (here: the one run), and
    # the daemon's log lines of the run are not in it
    assert result.stderr.splitlines()[-1].startswith("[" + "#" * 30 + "] 1/1")
    assert "phase" not in result.stderr
