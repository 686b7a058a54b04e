"""Simulated 4-jaw gripper on a pty, speaking `medportd.devices.gripper_codec`.

`GripperSim(config, object_between_jaws=callable)`: `start()` opens a pty (`port` is the slave's
path for the client); then either `start_realtime()` (a thread at feedback_rate_hz) or, in
lockstep, `step_to(t_s)`: the jaws move to simulated time t_s and one feedback frame goes out
at every feedback period k / feedback_rate_hz <= t_s (k = 1, 2, ...), commands read at each.
`step(dt_s)` is one such period of dt_s. `close()` is idempotent (the lifecycle of every
simulator: `sim.simulator`).

Jaw model: positions 1 (open) .. 0 (closed). Closing runs at 1/closing_time_s, opening at
1/opening_time_s (full travel). The world says through `object_between_jaws()` (or
`set_object_between_jaws(bool)`) whether the fuselage is between the jaws; if so, closing jaws
stop at `contact_position` and push with the commanded torque limit (load = torque), and the
gripper sets "closed on object" once all four touch. Without an object the jaws close fully with
a small load. Moving jaws show a friction load of 0.05.

A pty's line discipline hands bytes over asynchronously (within microseconds, but not inside
the write): a lockstep driver waits on the client's `fileno()` with a short timeout after
`step()`.

Faults (attributes of `faults`): `stuck_jaw` (index or None: that jaw does not move),
`silent` (no feedback), `corrupt_probability` (one byte of a frame flipped), `fault_flag`.
"""

from __future__ import annotations

import os
import random
import threading
import time
import tty
from dataclasses import dataclass

from medportd.config import SimGripperConfig
from medportd.devices import gripper_codec as codec
from medportd.sim.simulator import Simulator

JAWS = codec.JAWS
FRICTION_LOAD = 0.05


@dataclass
class GripperFaults:
    stuck_jaw: int | None = None
    silent: bool = False
    corrupt_probability: float = 0.0
    fault_flag: bool = False


class GripperSim(Simulator):
    def __init__(self, config: SimGripperConfig | None = None, object_between_jaws=None,
                 seed: int = 1):
        self.config = config or SimGripperConfig()
        self._object_hook = object_between_jaws
        self._object = False
        self.faults = GripperFaults()
        self.rng = random.Random(seed)
        self.position = [1.0] * JAWS
        self.load = [0.0] * JAWS
        self.commanded_closed = False
        self.torque = 0.0
        self.last_cmd_seq = 0
        self.fb_seq = 0
        self.commands: list[codec.GripperCommand] = []
        self.parser = codec.FrameParser()
        self.bad_commands = 0
        self.sim_time_s = 0.0
        self.bytes_written = 0        # feedback bytes the pty accepted
        self._frames_sent = 0          # feedback periods stepped (frames written or silent)
        self._master = None
        self._slave = None
        self.port = None
        self._thread = None
        self._closed = False
        self._lock = threading.Lock()

    def start(self) -> "GripperSim":
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._mark_started()
        return self

    def start_realtime(self) -> None:
        self._thread = threading.Thread(target=self._run, name="gripper-sim", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period_ns = int(1e9 / self.config.feedback_rate_hz)
        next_ns = time.monotonic_ns() + period_ns
        while not self._closed:
            now = time.monotonic_ns()
            if now < next_ns:
                time.sleep((next_ns - now) / 1e9)
            self.step(period_ns / 1e9)
            next_ns += period_ns
            now = time.monotonic_ns()
            if now > next_ns + period_ns:
                next_ns += ((now - next_ns) // period_ns) * period_ns

    @property
    def slave_fd(self) -> int:
        """The pty's reader side held by the simulator (-1: none)."""
        return -1 if self._slave is None else self._slave

    def receive_commands(self) -> int:
        """Read and apply the commands waiting now (lockstep drivers, before `step`); returns
        the sequence number of the last command seen."""
        with self._lock:
            if not self._closed:
                self._read_commands()
            return self.last_cmd_seq

    def set_object_between_jaws(self, present: bool) -> None:
        self._object = bool(present)

    def object_present(self) -> bool:
        return bool(self._object_hook()) if self._object_hook is not None else self._object

    def _read_commands(self) -> None:
        try:
            while True:
                data = os.read(self._master, 4096)
                if not data:
                    break
                self.parser.feed(data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            return
        while True:
            frame = self.parser.next_frame()
            if frame is None:
                break
            cmd = codec.decode_command(*frame)
            if cmd is None:
                self.bad_commands += 1
                continue
            self.commands.append(cmd)
            self.last_cmd_seq = cmd.cmd_seq
            if cmd.kind == codec.FrameType.CLOSE:
                self.commanded_closed = True
                self.torque = cmd.torque_fraction
            else:
                self.commanded_closed = False

    def step_to(self, t_s: float) -> None:
        """Lockstep: move the jaws to simulated time t_s [s], with a feedback frame at every
        feedback period due by then (commands read at each). Raises RuntimeError while the
        real-time thread runs."""
        if self._thread is not None:
            raise RuntimeError("step_to() is for lockstep; start_realtime() runs the clock")
        period_s = 1.0 / self.config.feedback_rate_hz
        while True:
            due_s = (self._frames_sent + 1) * period_s
            if due_s > t_s + 1e-9:
                break
            self.step(due_s - self.sim_time_s)
        if t_s > self.sim_time_s:
            self._advance(t_s - self.sim_time_s, feedback=False)

    def step(self, dt_s: float) -> None:
        """Advance dt_s: read commands, move the jaws, write one feedback frame."""
        self._advance(dt_s, feedback=True)

    def _advance(self, dt_s: float, feedback: bool) -> None:
        with self._lock:
            if self._closed:
                return
            self._read_commands()
            self.sim_time_s += dt_s
            # only closing jaws ask whether the fuselage is between them (opening ones never
            # use the answer): the world's hook judges the true pose, the costliest part here
            present = self.object_present() if self.commanded_closed else False
            stop_at = self.config.contact_position if present else 0.0
            moving = False
            for j in range(JAWS):
                if self.faults.stuck_jaw == j:
                    self.load[j] = FRICTION_LOAD if self.commanded_closed else 0.0
                    continue
                p = self.position[j]
                if self.commanded_closed:
                    if p > stop_at:
                        p = max(stop_at, p - dt_s / self.config.closing_time_s)
                        moving = moving or p > stop_at
                    elif present and p < stop_at:
                        pass                      # already inside: the object came late
                    if p <= stop_at + 1e-12 and present:
                        self.load[j] = self.torque
                    elif p <= 1e-12:
                        self.load[j] = FRICTION_LOAD
                    else:
                        self.load[j] = FRICTION_LOAD
                else:
                    if p < 1.0:
                        p = min(1.0, p + dt_s / self.config.opening_time_s)
                        moving = moving or p < 1.0
                    self.load[j] = FRICTION_LOAD if p < 1.0 else 0.0
                self.position[j] = p
            on_object = (self.commanded_closed and present and self.faults.stuck_jaw is None
                         and all(abs(p - stop_at) < 1e-9 for p in self.position))
            flags = ((codec.FLAG_CLOSED_ON_OBJECT if on_object else 0)
                     | (codec.FLAG_MOVING if moving else 0)
                     | (codec.FLAG_COMMANDED_CLOSED if self.commanded_closed else 0)
                     | (codec.FLAG_FAULT if self.faults.fault_flag else 0))
            if not feedback:
                return
            self._frames_sent += 1
            self.fb_seq = (self.fb_seq + 1) & 0xFF
            if self.faults.silent:
                return
            frame = bytearray(codec.encode_feedback(self.fb_seq, self.last_cmd_seq, flags,
                                                    self.position, self.load))
            if self.faults.corrupt_probability and \
                    self.rng.random() < self.faults.corrupt_probability:
                frame[self.rng.randrange(len(frame))] ^= 1 << self.rng.randrange(8)
            try:
                self.bytes_written += os.write(self._master, bytes(frame))
            except (BlockingIOError, OSError):
                pass

    def close(self) -> None:
        if self._closed:
            return
        with self._lock:
            self._closed = True
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass


# ---- program --------------------------------------------------------------------------------

def build_parser():
    from medportd.cli import args as types
    parser = types.ArgumentParser(prog="python -m medportd.sim.gripper",
                                  description="4-jaw gripper simulator on a pty (real time)")
    types.add_config_arguments(parser)
    parser.add_argument("--link", metavar="PATH",
                        help="keep a symlink to the pty at PATH (point devices.gripper.port here)")
    parser.add_argument("--closing-time", type=types.finite_float, metavar="S",
                        help="sim.gripper.closing_time_s")
    parser.add_argument("--opening-time", type=types.finite_float, metavar="S",
                        help="sim.gripper.opening_time_s")
    parser.add_argument("--contact-position", type=types.finite_float, metavar="X",
                        help="sim.gripper.contact_position (1 open .. 0 closed)")
    parser.add_argument("--feedback-rate", type=types.finite_float, metavar="HZ",
                        help="sim.gripper.feedback_rate_hz")
    parser.add_argument("--object", action="store_true",
                        help="the fuselage is between the jaws (closing stops on it)")
    parser.add_argument("--seed", type=types.non_negative_int, help="random seed (sim.seed)")
    parser.add_argument("--seconds", type=types.positive_float, help="stop after N seconds")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the simulator; print the port to open (the pty, or --link) on the first line."""
    import sys

    from medportd.cli.args import fail, simulator_config
    from medportd.errors import ConfigError
    from medportd.sim.run import run_until_stopped
    parser = build_parser()
    args = parser.parse_args(argv)
    flags = {"closing_time": "closing-time", "opening_time": "opening-time",
             "contact_position": "contact-position", "feedback_rate": "feedback-rate"}
    try:
        config, cfg = simulator_config(args, "gripper", flags,
                                       rename={"closing_time": "closing_time_s",
                                               "opening_time": "opening_time_s",
                                               "feedback_rate": "feedback_rate_hz"})
    except ConfigError as exc:
        return fail(parser.prog, str(exc))
    sim = GripperSim(cfg, seed=config.sim.seed if args.seed is None else args.seed).start()
    sim.set_object_between_jaws(args.object)
    port = sim.port
    if args.link:
        try:
            if os.path.islink(args.link):
                os.unlink(args.link)
            os.symlink(sim.port, args.link)
        except OSError as exc:
            sim.close()
            return fail(parser.prog, f"--link {args.link}: cannot make the link to the pty: "
                                     f"{exc.strerror or exc}")
        port = args.link
    sim.start_realtime()
    print(port, flush=True)

    def stop() -> None:
        sim.close()
        if args.link and os.path.islink(args.link):
            os.unlink(args.link)
    run_until_stopped(stop, args.seconds)
    print(f"gripper: commands {len(sim.commands)}, bad commands {sim.bad_commands}",
          file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
