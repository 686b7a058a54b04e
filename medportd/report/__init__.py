"""Reports formatted from recorder data (latency report, plots)."""
