"""``python -m cosim`` is the ``cosim`` command."""
from .cli import entry

entry()
