"""The two-stage decentralized Kalman filter (attitude, then position)."""
