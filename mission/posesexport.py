"""``mission export --format poses``: the sampled path as CSV, for tools outside the project.

One row ``x,y,yaw`` per sample of the plan's path (docs/plan-format.md: the plan frame, x east,
y north in metres around the origin, yaw in radians counter-clockwise from east, where the body
faces), in driving order, samples at most 0.10 m apart (0.05 m as planned). x, y are written to
the micrometre, yaw to the nanoradian. A path of millions of samples is written in chunks, so
the export needs no text copy of the whole file in memory.
"""

from __future__ import annotations

from typing import IO

import numpy as np

HEADER = "x,y,yaw\n"
_ROW = "%.6f,%.6f,%.9f\n"
_CHUNK = 65536  # rows formatted at a time


def write_poses_csv(poses: np.ndarray, out: IO[str]) -> int:
    """Write ``poses`` (M, 3) to ``out`` as CSV with a header; returns the rows written."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    out.write(HEADER)
    for start in range(0, len(poses), _CHUNK):
        rows = poses[start : start + _CHUNK].tolist()
        out.write("".join([_ROW % (x, y, yaw) for x, y, yaw in rows]))
    return len(poses)
