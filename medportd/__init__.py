"""medportd: the control daemon of the medPort base station.

One SCHED_FIFO process ticking at 250 Hz between the sensors (QTM motion capture, the aircraft's
IMU over a radio modem) and the robot (Yaskawa HC10DT P on a YRC1000 micro, plus the gripper).
See README.md for the operator guide.
"""

__version__ = "0.1.0"
