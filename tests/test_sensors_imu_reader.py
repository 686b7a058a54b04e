"""The IMU reader against the modem simulator (lockstep, pty and socket://) and raw pty bytes."""

from __future__ import annotations

import array
import dataclasses
import fcntl
import os
import termios
import time
import tty

import numpy as np
import pytest

from medportd.config import ImuConfig
from medportd.devices import imu_codec
from medportd.devices.base import DeviceHealth
from medportd.devices.imu import ImuReader
from medportd.errors import DeviceError
from medportd.rt.clock import VirtualClock
from medportd.sim.imu_modem import ImuFaults, ImuModem
from medportd.sim.truth import GRAVITY_MPS2, StillAircraft

PERIOD_S = 1 / 250


def reader_for(url, **overrides):
    reader = ImuReader(dataclasses.replace(ImuConfig(), port=url, **overrides))
    reader.open()
    return reader


def wait_waiting(reader, outstanding):
    """Wait (bounded) until `outstanding` bytes wait on the reader's descriptor: a pty hands
    bytes over through the kernel's flip buffer, a socket through the network stack."""
    waiting = array.array("i", [0])
    for _ in range(2000):
        if reader.fileno() < 0:
            return
        fcntl.ioctl(reader.fileno(), termios.FIONREAD, waiting, True)
        if waiting[0] >= outstanding:
            return
        time.sleep(0.0005)


def step(modem, reader, t_s):
    """Advance the modem and wait until what it wrote has reached the reader's side."""
    modem.step_to(t_s)
    wait_waiting(reader, modem.counters.bytes_written - reader.counters.bytes)


def run_ticks(modem, reader, ticks, start_tick=0, frames_per_tick=1):
    samples = []
    for tick in range(start_tick + 1, start_tick + ticks + 1):
        step(modem, reader, tick * frames_per_tick * PERIOD_S)
        sample = reader.poll()
        if sample is not None:
            samples.append((sample.seq, reader.counters.samples_since_last_poll))
    return samples


@pytest.fixture
def modem():
    with ImuModem(realtime=False, seed=4) as m:
        yield m


def test_values_equal_what_the_modem_sent_in_the_body_frame(modem):
    reader = reader_for(modem.url)
    try:
        step(modem, reader, PERIOD_S)
        sample = reader.poll()
        seq, timestamp_us, gyro, accel, status = modem.history[-1]
        assert (sample.seq, sample.timestamp_us, sample.status) == (seq, timestamp_us, status)
        assert tuple(sample.gyro_radps) == gyro and tuple(sample.accel_mps2) == accel
        assert abs(sample.accel_mps2[2] - GRAVITY_MPS2) < 0.2      # level at rest: +g on z
        assert sample.rx_ns > 0
    finally:
        reader.close()


def test_poll_returns_the_newest_sample_and_counts_what_it_consumed(modem):
    reader = reader_for(modem.url)
    try:
        got = run_ticks(modem, reader, ticks=10, frames_per_tick=3)
        assert got == [(3 * i - 1, 3) for i in range(1, 11)]
        assert reader.poll() is None and reader.counters.samples_since_last_poll == 0
        assert reader.counters.samples == reader.counters.frames == 30
    finally:
        reader.close()


def test_sample_is_one_preallocated_object_overwritten_in_place(modem):
    reader = reader_for(modem.url)
    try:
        step(modem, reader, PERIOD_S)
        first = reader.poll()
        gyro = first.gyro_radps
        step(modem, reader, 2 * PERIOD_S)
        second = reader.poll()
        assert second is first and second.gyro_radps is gyro and second.seq == 1
    finally:
        reader.close()


def test_dropouts_are_sequence_gaps():
    with ImuModem(realtime=False, faults=ImuFaults(dropouts=[(0.02, 0.04)])) as modem:
        reader = reader_for(modem.url)
        run_ticks(modem, reader, 20)
        assert reader.counters.seq_gaps == modem.counters.dropped == 5
        reader.close()


@pytest.mark.parametrize("fault", ["corrupt_probability", "byte_loss_probability"])
def test_damaged_frames_are_lost_alone_and_counted(fault):
    faults = ImuFaults(**{fault: 0.2})
    with ImuModem(realtime=False, faults=faults, seed=9) as modem:
        reader = reader_for(modem.url)
        run_ticks(modem, reader, 400)
        modem.faults = ImuFaults()
        run_ticks(modem, reader, 2, start_tick=400)
        damaged = modem.counters.corrupted + modem.counters.bytes_lost
        c = reader.counters
        assert damaged > 40
        assert c.frames == modem.counters.frames - damaged
        assert c.seq_gaps == damaged
        assert c.crc_errors + c.resyncs > 0 and c.crc_errors <= damaged
        reader.close()


def test_bursts_of_garbage_cost_no_frame():
    with ImuModem(realtime=False, faults=ImuFaults(burst_probability=0.1), seed=2) as modem:
        reader = reader_for(modem.url)
        run_ticks(modem, reader, 400)
        c = reader.counters
        assert modem.counters.bursts > 20
        assert c.frames == 400 and c.seq_gaps == 0
        assert c.resyncs == modem.counters.bursts
        reader.close()


def test_a_stalled_port_delivers_late_and_the_newest_wins():
    with ImuModem(realtime=False, faults=ImuFaults(stalls=[(0.02, 0.06)])) as modem:
        reader = reader_for(modem.url)
        got = run_ticks(modem, reader, 20)
        assert (14, 11) in got                       # ten held frames and one new, at once
        assert reader.counters.seq_gaps == 0 and len(got) == 10
        reader.close()


def test_fft_mounted_modem_is_mapped_by_config_axes():
    truth = StillAircraft(euler_rad=np.array([0.2, 0.0, 0.0]))
    with ImuModem(truth, realtime=False, gyro_sigma_radps=0.0, accel_sigma_mps2=0.0,
                  gyro_bias_radps=(0.1, 0.2, 0.3)) as modem:
        # The modem's IMU is mounted forward-right-down: its y and z are our -y and -z.
        modem.truth = _FrdTruth(truth)
        reader = reader_for(modem.url, body_axes=("+x", "-y", "-z"))
        step(modem, reader, PERIOD_S)
        sample = reader.poll()
        expected_force = truth.truth(0).specific_force_mps2
        assert np.allclose(sample.accel_mps2, expected_force, atol=1e-5)
        assert np.allclose(sample.gyro_radps, [0.1, -0.2, -0.3], atol=1e-6)
        reader.close()


class _FrdTruth:
    """Truth as a forward-right-down IMU would measure it."""

    def __init__(self, inner):
        self.inner = inner

    def truth(self, t_s):
        state = self.inner.truth(t_s)
        flip = np.array([1.0, -1.0, -1.0])
        return dataclasses.replace(state, body_rates_radps=state.body_rates_radps * flip,
                                   specific_force_mps2=state.specific_force_mps2 * flip)


def test_duplicates_resets_and_timestamp_wrap_from_raw_bytes():
    master, slave = os.openpty()
    tty.setraw(slave)
    reader = reader_for(os.ttyname(slave))
    try:
        written = [0]

        def send(frame):
            written[0] += os.write(master, frame)
            wait_waiting(reader, written[0] - reader.counters.bytes)

        def write(seq, timestamp):
            send(imu_codec.pack_frame(seq, timestamp, (0, 0, 0), (0, 0, 9.8)))

        write(1000, 2**32 - 4000)
        assert reader.poll().timestamp_us == 2**32 - 4000
        write(1000, 2**32 - 4000)                    # repeated
        write(998, 2**32 - 12000)                    # stale (within STALE_WINDOW)
        write(1002, 4000)                            # one lost, and the clock wraps
        sample = reader.poll()
        assert sample.seq == 1002 and sample.timestamp_us == 2**32 + 4000
        write(3, 100)                                # the aircraft restarted
        sample = reader.poll()
        assert sample.seq == 3 and sample.timestamp_us == 100
        c = reader.counters
        assert (c.duplicates, c.seq_gaps, c.seq_resets, c.samples) == (2, 1, 1, 3)
        send(imu_codec.pack_frame(4, 200, (0, 0, 0), (0, 0, 0), imu_codec.STATUS_SENSOR_FAULT))
        assert reader.poll().status == imu_codec.STATUS_SENSOR_FAULT
        assert reader.counters.flagged == 1
    finally:
        reader.close()
        os.close(master)
        os.close(slave)


def test_unplugged_pty_is_reported_and_reopened_outside_the_tick(tmp_path):
    link = str(tmp_path / "ttyIMU")
    with ImuModem(realtime=False, link_path=link) as modem:
        clock = VirtualClock(1_000_000_000)
        reader = ImuReader(dataclasses.replace(ImuConfig(), port=link), clock=clock)
        reader.open()
        step(modem, reader, PERIOD_S)
        assert reader.poll().seq == 0
        modem.unplug()
        assert reader.poll() is None and reader.lost and reader.counters.port_lost == 1
        assert reader.fileno() == -1 and reader.poll() is None
        modem.replug()
        assert reader.health() == DeviceHealth.DOWN and "lost" in reader.last_error
        assert reader.maintain(clock.now_ns()) is False      # not before reopen_interval_s
        clock.advance_by(int(reader.config.reopen_interval_s * 1e9))
        assert reader.maintain(clock.now_ns()) is True and not reader.lost
        assert reader.counters.reopens == 1
        step(modem, reader, 2 * PERIOD_S)
        assert reader.poll().seq == 1
        reader.close()


def test_closed_socket_is_reported_and_reconnected():
    with ImuModem(realtime=False, transport="tcp") as modem:
        reader = reader_for(modem.url, reopen_interval_s=0.01)
        step(modem, reader, PERIOD_S)
        assert reader.poll().seq == 0
        modem.unplug()
        assert reader.poll() is None and reader.lost
        time.sleep(0.02)
        assert reader.maintain()
        modem.step_to(2 * PERIOD_S)              # accepts the new connection, then writes
        for _ in range(100):
            sample = reader.poll()
            if sample is not None:
                break
            time.sleep(0.002)
        assert sample.seq == 1


def test_a_port_that_cannot_be_opened_is_a_setup_error_naming_the_key(tmp_path):
    reader = ImuReader(dataclasses.replace(ImuConfig(), port=str(tmp_path / "nope")))
    with pytest.raises(DeviceError, match="devices.imu.port"):
        reader.open(strict=True)
    assert reader.poll() is None and reader.health() == DeviceHealth.CLOSED


def test_a_missing_port_at_open_is_down_and_left_to_maintain(tmp_path):
    link = str(tmp_path / "ttyIMU")
    clock = VirtualClock(1_000_000_000)
    reader = ImuReader(dataclasses.replace(ImuConfig(), port=link), clock=clock)
    reader.open()
    assert reader.lost and "devices.imu.port" in reader.last_error and reader.poll() is None
    assert reader.health() == DeviceHealth.DOWN
    with ImuModem(realtime=False, link_path=link) as modem:
        clock.advance_by(int(reader.config.reopen_interval_s * 1e9))
        assert reader.maintain(clock.now_ns())
        step(modem, reader, PERIOD_S)
        assert reader.poll().seq == 0
        reader.close()


def test_modem_from_config_keeps_the_configured_link(tmp_path):
    from medportd.config import parse_config
    link = tmp_path / "imu-sim"
    config = parse_config(f"sim:\n  imu:\n    link_path: {link}\n    gyro_sigma_radps: 0.0\n",
                          "m.yaml", [f"devices.imu.port={link}"])
    with ImuModem.from_config(config.sim.imu, seed=config.sim.seed, realtime=False) as modem:
        reader = ImuReader(config.devices.imu)
        reader.open()
        step(modem, reader, PERIOD_S + config.sim.imu.latency_s)   # written after latency
        sample = reader.poll()
        assert sample.seq == 0 and tuple(sample.gyro_radps) == (0.0, 0.0, 0.0)
        reader.close()
