"""``python -m cosim.sweep ARGS`` = ``cosim sweep ARGS``."""
import sys

from .cli import main

sys.exit(main())
