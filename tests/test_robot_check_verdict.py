"""What `medportd robot-check` judges (issue 9 §3): the controller's sequence numbers, its
state and the kernel's arrival time of each state, not when the checker woke. A healthy link
with a late checker passes; a controller that skips states, stalls or sends late fails, each
with the check named."""

from __future__ import annotations

import json
import os
import socket
import time

import pytest

from medportd.cli.main import main
from medportd.cli.robot_check import failed_checks
from medportd.cli.robot_check_timing import ArrivalMonitor, KernelRxStamp
from yrc_sim_program import SimProcess

P = 4_000_000                     # one controller cycle [ns]


def on_grid(monitor, first_seq, n, jitter=lambda k: 50_000, read_late=lambda k: 30_000):
    for k in range(1, n + 1):
        arrival = k * P + jitter(k)
        monitor.arrival((first_seq + k) & 0xFF, arrival, arrival + read_late(k))


def test_a_late_checker_is_a_host_figure_not_a_late_state():
    m = ArrivalMonitor(P, 0)
    m.reference(10, 50_000)
    on_grid(m, 10, 100, read_late=lambda k: 9_000_000 if k == 50 else 30_000)
    m.finish(101 * P)
    assert m.late_states == 0 and m.late_at == []
    assert m.host_late_us()["max"] == 9000.0 and m.host_late_us()["p50"] == 30.0
    assert m.interval_us()["max"] == 4000.0


def test_a_state_more_than_half_a_cycle_late_is_one_late_state():
    m = ArrivalMonitor(P, 0)
    m.reference(0, 0)
    on_grid(m, 0, 60, jitter=lambda k: {20: 2_100_000, 40: 1_900_000}.get(k, 0))
    m.finish(61 * P)
    assert m.late_states == 1                     # 2.1 ms late; 1.9 ms is within the slack
    assert m.late_at == [{"t_s": 0.0821, "seq": 20, "late_us": 2100.0}]
    assert m.max_late_ns == 2_100_000


def test_lost_states_are_counted_by_the_sequence_not_as_late():
    """The controller's counter says how many cycles passed: a gap of three sequence numbers
    in 12 ms is on time (the lost states are the client's lost_states)."""
    m = ArrivalMonitor(P, 0)
    m.reference(250, 0)
    for seq, t in ((251, P), (254, 4 * P), (255, 5 * P), (0, 6 * P), (1, 7 * P)):
        m.arrival(seq, t, t + 20_000)
    m.finish(8 * P)
    assert m.late_states == 0


def test_a_silence_at_the_end_of_the_run_is_a_late_state():
    m = ArrivalMonitor(P, 0)
    m.reference(0, 0)
    on_grid(m, 0, 10, jitter=lambda k: 0)
    m.finish(10 * P + P + P // 2)                 # exactly allowed
    assert m.late_states == 0
    m = ArrivalMonitor(P, 0)
    m.reference(0, 0)
    on_grid(m, 0, 10, jitter=lambda k: 0)
    m.finish(30 * P)
    assert m.late_states == 1 and m.late_at[0]["seq"] == 11


def test_an_unstamped_state_leaves_the_next_interval_unjudged():
    m = ArrivalMonitor(P, 0)
    m.reference(0, 0)
    m.arrival(1, P, P)
    m.unstamped(2)
    m.arrival(3, 9 * P, 9 * P)                    # unknown reference: not judged
    m.arrival(4, 10 * P, 10 * P)
    assert m.late_states == 0 and m.unstamped_states == 1


def test_the_kernel_stamp_is_the_arrival_not_the_read():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        stamp = KernelRxStamp(rx.fileno())
        assert stamp.enable()
        # The kernel turns receive timestamping on for the whole system from a deferred work
        # item the first time a socket asks for it; a datagram that arrives before that is
        # stamped when it is read. Hence a primer, and the best of three tries.
        tx.sendto(b"primer", rx.getsockname())
        time.sleep(0.05)
        rx.recv(64)
        tries = []
        for _ in range(3):
            tx.sendto(b"state", rx.getsockname())
            sent = time.monotonic_ns()
            time.sleep(0.02)
            rx.recv(64)
            read = time.monotonic_ns()
            arrived = stamp.read()
            assert arrived is not None
            tries.append((arrived - sent, read - arrived))
            if arrived <= sent + 1_000_000:       # loopback delivers within sendto
                break
        after_send, before_read = tries[-1]
        assert after_send <= 1_000_000, tries
        assert before_read >= 19_000_000, tries   # the 20 ms the reader slept
    finally:
        rx.close()
        tx.close()


def _report(**changes):
    report = {"interrupted": False, "lost_states": 0, "stall_cycles": 0, "run_out_cycles": 0,
              "host_stall_cycles": 0,
              "states": 750, "late_states": 0, "late_allowed": 7, "late_max_us": 0.0,
              "host_late_us": {"p50": 60.0, "p99": 90.0, "p999": 300.0, "max": 9000.0},
              "sync_state_available": True,
              "in_sync": True, "out_of_sync_cycles": 0, "fault": None, "demo_mode": False,
              "missed": 0, "superseded": 0}
    report.update(changes)
    return report


def test_the_late_budget_is_a_share_of_the_states():
    m = ArrivalMonitor(P, 0)
    assert (m.late_allowed(750), m.late_allowed(250), m.late_allowed(99)) == (7, 2, 0)


def test_a_read_that_drains_several_states_counts_the_wait_from_the_oldest():
    m = ArrivalMonitor(P, 0)
    m.reference(0, 0)
    m.arrival(1, P, P + 50_000)
    m.arrival(5, 5 * P, 5 * P + 100_000, drained=4)   # states 2..5 waited: the checker slept
    assert m.host_late_us()["max"] == 12_100.0 and m.late_states == 0


def test_host_figures_are_not_checks_and_each_link_check_is_named():
    assert failed_checks(_report(missed=7, superseded=3)) == []
    assert failed_checks(_report(late_states=7, late_max_us=12_000.0)) == []   # the budget
    assert failed_checks(_report(stall_cycles=6, host_stall_cycles=6)) == []   # the host's
    for changes, words in (({"lost_states": 2}, "lost states: 2"),
                           ({"stall_cycles": 1}, "stalled cycles: 1"),
                           ({"stall_cycles": 7, "host_stall_cycles": 5}, "stalled cycles: 2"),
                           ({"late_states": 8, "late_max_us": 2500.0}, "late states: 8 of 750"),
                           ({"in_sync": False, "out_of_sync_cycles": 4}, "not in sync"),
                           ({"fault": "LINK_LOST"}, "fault: LINK_LOST"),
                           ({"demo_mode": True}, "DEMO_MODE")):
        failed = failed_checks(_report(**changes))
        assert len(failed) == 1 and words in failed[0], (changes, failed)


# ---- against the simulator program: unhealthy controllers fail, each for its reason ---------

def check(sim, capsys, *extra):
    rc = main(["robot-check", *sim.args(), "--json", "--set", "devices.yrc.hello_delay_s=0.02",
               *extra])
    return rc, json.loads(capsys.readouterr().out)


@pytest.fixture
def unhealthy(request):
    s = SimProcess(*request.param)
    yield s
    s.stop()


@pytest.mark.parametrize("unhealthy", [("--silent-after", "0.3", "--silent-for", "0.1")],
                         indirect=True)
def test_a_controller_that_skips_states_fails(unhealthy, capsys):
    rc, report = check(unhealthy, capsys, "--seconds", "0.8")
    assert rc == 1
    assert report["lost_states"] >= 20            # 25 states built and not sent
    assert any(f.startswith("lost states") for f in report["failed_checks"])


@pytest.mark.parametrize("unhealthy", [("--stall-after", "0.3", "--stall-for", "0.15")],
                         indirect=True)
def test_a_controller_whose_clock_stalls_fails_without_a_gap_in_its_sequence(unhealthy,
                                                                              capsys):
    """Silent for longer than devices.yrc.link_timeout_s (0.1 s): LINK_LOST, and the state
    after the silence is late by the kernel's clock; the sequence has no gap."""
    rc, report = check(unhealthy, capsys, "--seconds", "0.8")
    assert rc == 1
    assert report["lost_states"] == 0
    assert report["late_states"] >= 1 and report["late_max_us"] >= 140_000
    assert report["arrival_timestamps"] == "kernel"
    assert "fault: LINK_LOST" in report["failed_checks"]
    assert int(unhealthy.stop()["clock_late_max_us"]) >= 145_000    # its own clock says so


@pytest.mark.parametrize("unhealthy", [("--stall-after", "0.3", "--stall-for", "0.05")],
                         indirect=True)
def test_a_short_stall_of_the_controller_is_one_late_state_and_no_stall(unhealthy, capsys):
    """50 ms without a state (less than link_timeout_s): one late state, within the budget of
    a 0.8 s run; the cycle after it still gives the checker a full cycle to answer the state it
    sent late (the simulator used to start that cycle with what was left of a period, and the
    controller then reported RUN_STALL although the checker had answered within 1 ms)."""
    rc, report = check(unhealthy, capsys, "--seconds", "0.8")
    assert report["lost_states"] == 0 and report["fault"] is None
    assert report["late_states"] >= 1 and report["late_max_us"] >= 40_000
    assert any(late["late_us"] >= 40_000 for late in report["late_at"])
    if report["host_late_us"]["max"] < 3_000:     # the checker answered in time
        assert report["stall_cycles"] == 0, report["failed_checks"]
    assert int(unhealthy.stop()["clock_late_max_us"]) >= 45_000


@pytest.mark.parametrize("unhealthy", [("--delay", "0.2", "--delay-s", "0.005")],
                         indirect=True)
def test_a_controller_that_sends_its_states_late_fails(unhealthy, capsys):
    rc, report = check(unhealthy, capsys, "--seconds", "0.8")
    assert rc == 1
    assert report["late_states"] >= 5             # ~40 of ~200 states sent 5 ms late
    assert report["late_max_us"] >= 2_000
    assert any(f.startswith("late states") for f in report["failed_checks"])
    assert int(unhealthy.stop()["states_delayed"]) >= 5


def test_robot_check_puts_the_process_back_as_it_was(capsys):
    """robot-check takes SCHED_FIFO and its CPUs when allowed, and gives them back (it also
    runs inside other programs, as here)."""
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
              os.sched_getaffinity(0))
    s = SimProcess()
    try:
        rc, report = check(s, capsys, "--seconds", "0.3")
    finally:
        s.stop()
    assert rc in (0, 1)                           # 1 only if the shared machine made it late
    assert report["realtime"]                     # what it ran at, in words
    after = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
             os.sched_getaffinity(0))
    assert after == before


def test_no_rt_stays_at_normal_priority(capsys):
    s = SimProcess()
    try:
        rc, report = check(s, capsys, "--seconds", "0.2", "--no-rt")
    finally:
        s.stop()
    assert report["realtime"] == "normal priority (--no-rt)"
    assert report["realtime_refused"] == []


def test_a_state_delayed_by_our_late_answer_is_not_the_controllers_lateness():
    """In RUN the controller waits up to a cycle for our command and sends its next state when
    the command comes: a state after a late answer is due from the answer, not the grid."""
    m = ArrivalMonitor(P, 0)
    m.reference(0, 0)
    m.answered(100_000)
    m.arrival(1, P, P + 60_000)
    m.answered(P + 3_500_000)                     # we answered state 1 3.5 ms late
    m.arrival(2, P + 3_700_000, P + 3_760_000)    # state 2 came 0.2 ms after our answer
    m.answered(P + 3_800_000)
    m.arrival(3, 3 * P + 50_000, 3 * P + 90_000)
    assert m.late_states == 0
    m.answered(3 * P + 200_000)
    m.arrival(4, 4 * P + 2_600_000, 4 * P + 2_700_000)    # on time answer, late state
    assert m.late_states == 1 and m.late_at[0]["seq"] == 4


# ---- the simulated controller's own clock ---------------------------------------------------

def test_the_simulators_clock_lateness_figures():
    from medportd.sim.yrc_controller import ClockLateness
    lateness = ClockLateness()
    for late_ns in [50_000] * 990 + [2_500_000] * 9 + [60_000_000]:
        lateness.add(late_ns)
    figures = lateness.summary()
    assert figures["clock_cycles"] == 1000 and figures["clock_late_p50_us"] == 100
    assert figures["clock_late_p999_us"] == 2600 and figures["clock_late_max_us"] == 60_000
    assert figures["clock_late_over_2ms"] == 10


def test_the_simulator_runs_apart_from_the_daemons_cpus():
    from medportd.sim.yrc_controller import clock_cpus
    assert clock_cpus((1,), {0, 1}) == (0,)
    assert clock_cpus((1,), {0, 1, 2, 3}) == (0, 2, 3)
    assert clock_cpus((0, 1), {0, 1}) == ()       # nothing left: leave it as is
    assert clock_cpus((), {0, 1}) == ()
    assert clock_cpus((7,), {0, 1}) == ()          # rt.cpus not on this machine


def test_a_late_simulator_cycle_still_gives_the_client_a_cycle_to_answer():
    from medportd.sim.yrc_controller import command_window_end
    assert command_window_end(100 * P, 99 * P + 200_000, P) == 101 * P      # on time
    # the last state went out 3.9 ms after this cycle's tick (the thread woke late): the
    # client still has a whole cycle to answer it, not 0.1 ms
    assert command_window_end(100 * P, 100 * P + 3_900_000, P) == 101 * P + 3_900_000


# ---- whose stall ------------------------------------------------------------------------------

def test_stalls_after_states_this_host_slept_through_are_the_hosts():
    from medportd.cli.robot_check_timing import StallAttribution
    a = StallAttribution(P)
    a.answered(0, 100_000)                        # in time
    a.read(new_stalls=5, drained=6)               # asleep 24 ms: states 2..6 had no answer
    assert (a.host_stalls, a.link_stalls) == (5, 0)
    a.read(new_stalls=6, drained=6)               # the first one stalled too: the link's
    assert (a.host_stalls, a.link_stalls) == (10, 1)


def test_a_stall_after_an_answer_in_time_is_the_links_and_after_a_late_one_the_hosts():
    from medportd.cli.robot_check_timing import StallAttribution
    a = StallAttribution(P)
    a.answered(0, 200_000)
    a.read(new_stalls=1, drained=1)               # we answered at once: a lost command
    assert (a.host_stalls, a.link_stalls) == (0, 1)
    a.answered(10 * P, 10 * P + 3_800_000)        # 3.8 ms after the arrival: late
    a.read(new_stalls=1, drained=1)
    assert (a.host_stalls, a.link_stalls) == (1, 1)
    a.unanswered()                                # nothing sent for the newest
    a.read(new_stalls=2, drained=2)
    assert (a.host_stalls, a.link_stalls) == (3, 1)
    a.read(new_stalls=0, drained=1)
    assert (a.host_stalls, a.link_stalls) == (3, 1)


@pytest.mark.parametrize("unhealthy", [("--lose-commands", "0.05",)], indirect=True)
def test_a_link_that_loses_commands_fails_on_its_stalls(unhealthy, capsys):
    rc, report = check(unhealthy, capsys, "--seconds", "0.8")
    lost = int(unhealthy.stop()["commands_lost"])
    assert lost >= 3                              # ~5 % of ~200
    assert rc == 1
    assert report["stall_cycles"] - report["host_stall_cycles"] >= 3
    assert any(f.startswith("stalled cycles") for f in report["failed_checks"])
