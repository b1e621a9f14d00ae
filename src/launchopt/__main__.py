"""``python -m launchopt`` runs the command line."""

from .cli import entry

entry()
