"""`mission run`: the companion computer's loop (see docs/run.md).

Pure parts (no I/O): :mod:`.clock` (the vehicle's clock as seen from here), :mod:`.estimator`
(Kalman filter over GNSS and heading), :mod:`.triggers` (when a planned weed is under the
tool), :mod:`.segments` (plans larger than the vehicle's mission memory). :mod:`.loop` wires
them to the MAVLink and CAN links and the run log.
"""
