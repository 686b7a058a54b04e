"""`medportd sim` in real time: the world in this process, the daemon as its own process.

- The world (`World(realtime=True)`) runs every simulator on its own clock (QTM's capture
  thread, the IMU modem's thread, the controller's 4 ms interpolation clock, the gripper's
  feedback thread) and a truth thread that updates the arm, the aircraft, contact and capture at
  250 Hz on CLOCK_MONOTONIC. This process keeps off the daemon's CPU (it takes the CPUs the
  daemon's `rt.cpus` leaves, when there are any) and, where this user may, runs its threads
  with SCHED_FIFO `SIMULATOR_PRIORITY_BELOW` under the daemon's priority (threads inherit the
  policy of the thread that starts them): a real controller, camera system and modem keep time
  whatever else the machine does, and a simulated one must too, or the daemon would be judged
  on the simulator's lateness. The GIL's switch interval is 0.5 ms for the same reason.
- The daemon is `python -m medportd --config <the run's config> --method M --seconds N`, the
  production start-up: SCHED_FIFO, mlockall and affinity where this user may set them (else
  `--no-rt`, said in the report), its real clock, its own recorder ring and control socket in a
  scratch directory. The run's config is the given one with `devices.*` pointed at the
  simulators.
- This process arms through the control socket (`{"cmd": "arm"}`, from `sim.world.arm_after_s`
  every 0.1 s until accepted), polls `status` every 20 ms for the phase and the abort reason,
  and judges the outcome as in lockstep. At the end it stops the daemon (SIGTERM: it ramps the
  arm to rest and closes the link) and reads its recorder ring for the tick figures and the
  per-tick table.

World time 0 is the moment the daemon answers its first `status` (its devices are open): the
aircraft waits at the approach start until then. Both processes read CLOCK_MONOTONIC, so the
daemon's tick times and the world's log are on one time axis.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from medportd.errors import MedportError
from medportd.rt.recorder import read_records
from medportd.sim.lockstep import ARM_RETRY_S, SimRun, _collect, config_yaml, daemon_config
from medportd.sim.world import World

TRUTH_PERIOD_S = 0.004
SIMULATOR_PRIORITY_BELOW = 10
SWITCH_INTERVAL_S = 0.0005
STATUS_PERIOD_S = 0.02
START_TIMEOUT_S = 60.0


class RealtimeSimError(MedportError):
    """The real-time simulated station could not be run (the daemon did not come up)."""


class ControlClient:
    """A minimal medportctl: one connection, one JSON line per request and reply."""

    def __init__(self, path: str, timeout_s: float = 1.0):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        self.sock.connect(path)
        self.buffer = b""

    def request(self, cmd: str) -> dict:
        self.sock.sendall(json.dumps({"cmd": cmd}).encode() + b"\n")
        while b"\n" not in self.buffer:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("the daemon closed the control socket")
            self.buffer += chunk
        line, _, self.buffer = self.buffer.partition(b"\n")
        return json.loads(line)

    def close(self) -> None:
        self.sock.close()


def realtime_allowed(priority: int) -> bool:
    """May this user set SCHED_FIFO at `priority`? (root, or RLIMIT_RTPRIO high enough)."""
    if os.geteuid() == 0:
        return True
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return soft == resource.RLIM_INFINITY or soft >= priority


def _simulators_in_real_time(config) -> str:
    """SCHED_FIFO for this thread (and so for every thread it starts), below the daemon."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    priority = max(1, config.rt.priority - SIMULATOR_PRIORITY_BELOW)
    if not realtime_allowed(priority):
        return "normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"normal scheduling ({exc.strerror})"
    return f"SCHED_FIFO {priority}"


def _keep_off_daemon_cpus(config) -> None:
    cpus = set(range(os.cpu_count() or 1))
    rest = cpus - set(config.rt.cpus)
    if rest:
        try:
            os.sched_setaffinity(0, rest)
        except OSError:
            pass


def _truth_thread(world: World, t0_ns: int, stop: threading.Event) -> None:
    period_ns = int(TRUTH_PERIOD_S * 1e9)
    next_ns = t0_ns + period_ns
    while not stop.is_set():
        now = time.monotonic_ns()
        if now < next_ns:
            time.sleep((next_ns - now) / 1e9)
        world.update_realtime((time.monotonic_ns() - t0_ns) / 1e9)
        next_ns += period_ns
        now = time.monotonic_ns()
        if now > next_ns + period_ns:                  # late: skip whole periods
            next_ns += ((now - next_ns) // period_ns) * period_ns


def run_realtime(config, *, seed: int, method: str = "predictive",
                 seconds: float | None = None) -> SimRun:
    """One run in real time (module docstring). Raises RealtimeSimError when the daemon does
    not start (its output is in the message)."""
    wall_start = time.monotonic()
    w = config.sim.world
    run_seconds = float(seconds) if seconds is not None else w.max_seconds
    world = World(config, seed=seed, realtime=True)
    _keep_off_daemon_cpus(config)
    previous_policy = os.sched_getscheduler(0), os.sched_getparam(0)
    previous_switch = sys.getswitchinterval()
    _simulators_in_real_time(config)
    with tempfile.TemporaryDirectory(prefix="medportd-sim-rt-") as tmp:
        workdir = Path(tmp)
        world.start()
        stop = threading.Event()
        truth = None
        daemon = None
        client = None
        output = open(workdir / "daemon.log", "w+b")
        refusals: list = []
        try:
            dconfig = daemon_config(config, world, workdir, run_seconds + 30.0)
            config_path = workdir / "medport.yaml"
            config_path.write_text(config_yaml(dconfig), encoding="utf-8")
            package_root = str(Path(__file__).resolve().parent.parent.parent)
            env = dict(os.environ, PYTHONPATH=os.pathsep.join(
                [package_root, *filter(None, [os.environ.get("PYTHONPATH")])]))
            command = [sys.executable, "-m", "medportd", "--config", str(config_path),
                       "--method", method, "--seconds", f"{run_seconds + 30.0:g}"]
            if not realtime_allowed(dconfig.rt.priority):
                command.append("--no-rt")
            daemon = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT, env=env,
                                      cwd=tmp)
            client = _wait_for_daemon(daemon, dconfig.control.socket, output)
            t0_ns = time.monotonic_ns()
            world.begin_realtime(t0_ns)
            truth = threading.Thread(target=_truth_thread, args=(world, t0_ns, stop),
                                     name="world-truth", daemon=True)
            truth.start()
            armed = False
            next_arm_s = w.arm_after_s
            while True:
                time.sleep(STATUS_PERIOD_S)
                t_s = (time.monotonic_ns() - t0_ns) / 1e9
                if daemon.poll() is not None:
                    raise RealtimeSimError("the daemon exited during the run:\n"
                                           + _tail(output))
                status = client.request("status")
                phase = status.get("phase")
                world.observe_station(t_s, phase.upper() if phase else None,
                                      status.get("abort_reason"))
                if not armed and world.outcome is None and t_s >= next_arm_s:
                    reply = client.request("arm")
                    if reply.get("ok"):
                        armed = True
                    else:
                        reason = reply.get("error", "refused")
                        if not refusals or refusals[-1][1] != reason:
                            refusals.append((round(t_s, 3), reason))
                        next_arm_s = t_s + ARM_RETRY_S
                if t_s >= run_seconds:
                    break
                if seconds is None and world.outcome is not None and \
                        t_s >= world.outcome_t_s + w.settle_s:
                    break
            simulated_s = (time.monotonic_ns() - t0_ns) / 1e9
            if not armed:
                world.refuse_arm(simulated_s, refusals[-1][1] if refusals else "never asked")
            stop.set()
            truth.join(timeout=1.0)
            client.close()
            client = None
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                daemon.kill()
                daemon.wait()
            header, records = read_records(dconfig.recorder.path)
        finally:
            stop.set()
            if client is not None:
                client.close()
            if daemon is not None and daemon.poll() is None:
                daemon.kill()
                daemon.wait()
            if truth is not None:
                truth.join(timeout=1.0)
            world.close()
            output.close()
            sys.setswitchinterval(previous_switch)
            try:
                os.sched_setscheduler(0, *previous_policy)
            except OSError:
                pass
    return _collect(world, records, header, t0_ns, simulated_s, time.monotonic() - wall_start,
                    refusals, config)


def _wait_for_daemon(daemon, control_path: str, output) -> ControlClient:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if daemon.poll() is not None:
            raise RealtimeSimError(f"the daemon exited at start-up (exit {daemon.returncode}):\n"
                                   + _tail(output))
        if os.path.exists(control_path):
            try:
                client = ControlClient(control_path)
                if client.request("status").get("ok"):
                    return client
                client.close()
            except OSError:
                pass
        time.sleep(0.05)
    raise RealtimeSimError(f"the daemon did not answer on {control_path} within "
                           f"{START_TIMEOUT_S:.0f} s:\n" + _tail(output))


def _tail(output, lines: int = 20) -> str:
    output.flush()
    output.seek(0)
    text = output.read().decode(errors="replace").splitlines()
    return "\n".join(text[-lines:])
