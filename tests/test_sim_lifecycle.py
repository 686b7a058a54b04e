"""The lifecycle every device simulator shares (medportd.sim.simulator): start, close, with."""

from __future__ import annotations

import threading

import pytest

from medportd.sim.gripper import GripperSim
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmServer
from medportd.sim.simulator import Simulator
from medportd.sim.yrc_controller import YrcControllerSim

SIMULATORS = {
    "qtm": lambda: QtmServer(port=0),
    "imu": lambda: ImuModem(realtime=False),
    "robot": lambda: YrcControllerSim(),
    "gripper": lambda: GripperSim(),
}


@pytest.mark.parametrize("name", SIMULATORS)
def test_a_with_block_starts_a_simulator_once_and_closes_it_idempotently(name):
    threads_before = threading.active_count()
    simulator = SIMULATORS[name]()
    assert isinstance(simulator, Simulator)
    assert not simulator.started and simulator.start_ns == 0
    with simulator as entered:
        assert entered is simulator and simulator.started and simulator.start_ns > 0
    simulator.close()                                # idempotent
    simulator.stop()                                 # the same call
    assert threading.active_count() <= threads_before


@pytest.mark.parametrize("name", SIMULATORS)
def test_entering_a_started_simulator_does_not_start_it_again(name):
    simulator = SIMULATORS[name]().start()
    start_ns = simulator.start_ns
    with simulator as entered:
        assert entered is simulator and simulator.start_ns == start_ns
    simulator.close()
