"""`mission run`: the companion computer's loop (see docs/run.md).

Pure parts (no I/O): :mod:`.clock` (the vehicle's clock as seen from here), :mod:`.estimator`
(Kalman filter over GNSS and heading), :mod:`.triggers` (when a planned weed is under the
tool), :mod:`.segments` (plans larger than the vehicle's mission memory), :mod:`.route` and
:mod:`.weeds` (the plan as the run tracks it), and the policies that return decisions:
:mod:`.trigger_policy`, :mod:`.speed`. State: :mod:`.vehicle` (the vehicle as last heard),
:mod:`.handover` (segment handover, the thread-safe hand-off with the upload worker),
:mod:`.uploads` (mission transfers in a worker thread), :mod:`.telemetry` (position messages
into the filter and the log).
:mod:`.loop` is the message pump and the lifecycle that wires them to the MAVLink link
(commands through :mod:`link.mavlink.command`), the CAN tool (:mod:`.canlog`) and the run log.
"""
