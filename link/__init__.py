"""MAVLink and CAN: ground client, vehicle side, simulated rover and tool. Knows no planner."""
