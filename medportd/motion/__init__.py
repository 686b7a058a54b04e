"""Robot model, inverse kinematics, jerk-limited smoothing and setpoint validation."""
