"""Command-line entry points: `medportd` (cli.main) and `medportctl` (cli.ctl)."""
