"""``python -m nodegraph``: the same command line as ``nodegraph``."""
import sys

from .cli import main

sys.exit(main())
