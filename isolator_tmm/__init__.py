"""isolator-tmm: parallel vibration isolators by the discrete-time transfer matrix method."""

__version__ = "0.1.0"
