"""Command-line entry points: ``rpv-node``, ``rpv-sim``, ``rpv-conn``."""
