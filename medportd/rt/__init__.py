"""The real-time runtime: scheduling, clocks, the tick recorder and sd_notify."""
