"""`python -m medportd` is the `medportd` command."""

import sys

from medportd.cli.main import main

sys.exit(main())
