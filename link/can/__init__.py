"""CAN link to the weed-extraction tool: protocol (DBC via cantools), buses, client, simulator.

See docs/can-protocol.md. This package imports nothing from planner/ or mission/.
"""
