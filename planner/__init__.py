"""The pure planning core: no I/O, no knowledge of links or logs."""
