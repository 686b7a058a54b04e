"""Task space, success probability F_t and the catch phase state machine."""
