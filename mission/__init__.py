"""weed-mission: the command line and the I/O that wires planner, link and replay together."""

__version__ = "0.1.0"
