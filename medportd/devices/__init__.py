"""Device links, one module per device; each device's codec is shared with its simulator."""
