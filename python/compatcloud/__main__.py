"""``python -m compatcloud``: the command line."""

import sys

try:
    from .workflow.cli import main
except KeyboardInterrupt:  # Ctrl-C while the modules load: as after it, one line
    print("compatcloud: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
