"""fdid: on-board fault detection and identification for multirotors, over MAVLink."""

__version__ = "0.1.0"
