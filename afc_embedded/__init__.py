"""afc: antifragile trajectory tracking for powered wheelchairs, over CAN."""

__version__ = "0.1.0"
