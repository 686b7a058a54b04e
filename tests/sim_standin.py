"""A bench stand-in for the station's tick handler, for the world's own tests: it opens the
four real device clients from the config, polls them every tick, answers every robot state with
a command to stay where the arm is, and can close the gripper on request. No filter, no state
machine: it tests the world and the lockstep plumbing, not the catch."""

from __future__ import annotations

import numpy as np

from medportd.devices.gripper import GripperClient
from medportd.devices.imu import ImuReader
from medportd.devices.qtm import QtmClient
from medportd.devices.yrc import YrcClient
from medportd.rt.recorder import Field


class HoldStation:
    def __init__(self, config, clock, recorder, notifier=None, *, devices_enabled=True,
                 realtime=False, method="predictive"):
        self.config = config
        self.clock = clock
        self.recorder = recorder
        clock_ns = clock.now_ns
        self.devices = {
            "qtm": QtmClient(config.devices.qtm, clock_ns=clock_ns),
            "imu": ImuReader(config.devices.imu, clock_ns=clock_ns),
            "yrc": YrcClient(config.devices.yrc, config.robot, clock_ns=clock_ns),
            "gripper": GripperClient(config.devices.gripper, clock_ns=clock_ns),
        }
        self.phase = None
        self.catch = None
        self.q_hold = None
        self.qtm_poses = []          # (tick, frame, x) of every pose polled
        self.imu_samples = 0
        self.close_gripper_at_tick = None
        self.move_after_tick = None      # then joint S turns at move_rate_radps
        self.move_rate_radps = 0.2
        self.phase_value = -1            # written into the record's phase field
        self.loop = None

    def open_devices(self):
        d = self.devices
        d["qtm"].open()
        d["imu"].open()
        first = d["yrc"].start()
        self.q_hold = np.array(first.pos_set_rad, dtype=float)
        d["gripper"].start()

    def close_devices(self):
        for device in self.devices.values():
            device.close()

    def wake_fds(self):
        return (self.devices["yrc"].fileno(),)

    def read(self, loop):
        d = self.devices
        pose = d["qtm"].poll()
        if pose is not None:
            self.qtm_poses.append((loop.tick, pose.frame, float(pose.position_m[0])))
        if d["imu"].poll() is not None:
            self.imu_samples += 1
        state = d["yrc"].poll()
        if state is not None:
            self.recorder.scratch_f[Field.q_feedback_rad:Field.q_feedback_rad + 6] = \
                state.pos_fb_rad
        d["gripper"].poll()

    def update(self, loop):
        pass

    def write(self, loop):
        if self.move_after_tick is not None and loop.tick >= self.move_after_tick:
            self.q_hold[0] += self.move_rate_radps * 0.004
        self.recorder.scratch_i[Field.phase] = self.phase_value
        self.devices["yrc"].command(self.q_hold)
        self.recorder.scratch_f[Field.q_setpoint_rad:Field.q_setpoint_rad + 6] = self.q_hold
        if self.close_gripper_at_tick is not None and loop.tick == self.close_gripper_at_tick:
            self.devices["gripper"].close_on()

    def on_fault(self, loop, exc):
        raise exc

    def arm(self):
        return None
