"""Software-in-the-loop rover: an ArduPilot-Rover-like MAVLink vehicle on one simulated clock.

Modules: :mod:`clock` (the simulated clock), :mod:`heading` (MAVLink heading <-> plan yaw),
:mod:`vehicle` (kinematic car), :mod:`follower` (mission execution and steering),
:mod:`gnss` (receiver noise and dropouts), :mod:`rover` (MAVLink vehicle and its host loop).
See docs/sim.md. Knows no planner: every robot number comes in as a plain value.
"""
