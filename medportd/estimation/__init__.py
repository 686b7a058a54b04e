"""The two-stage decentralized Kalman filter (attitude, then position).

`TwoStageFilter` (filter.py) is the one the loop uses; `AttitudeStage` (attitude.py) and
`PositionStage` (position.py) are its stages; `Gate` (gate.py) the innovation gate;
`sensor_log` the replay CSV formats.
"""
