"""MAVLink mission protocol: ground client, vehicle-side server, signing, fence items.

Importing this package selects MAVLink 2 for pymavlink (``MAVLINK20``) before any
connection is made: signing and the mission_type field only exist in MAVLink 2.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

if not getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0").startswith("2"):
    mavutil.set_dialect("ardupilotmega")
