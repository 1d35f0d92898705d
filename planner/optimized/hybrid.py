"""Mixed fields: corridors where the weeds are dense, a tour for the rest.

Clustered fields (the thesis's cases 2-4) are dense in a few places and sparse elsewhere;
neither builder suits the whole field. Here the dense places are found on a grid (cells whose
3 x 3 neighbourhood holds at least ``min_density`` weeds per square metre, joined into
8-connected components), each
component gets its own corridor sweep (a *chunk*: a run of route poses), the weeds no chunk
covers get a tour, and every chunk is spliced into that tour where it adds the least cost,
driven in whichever direction is cheaper.
"""

from __future__ import annotations

import numpy as np

from geodesy.angles import wrap_angle


def dense_components(xy: np.ndarray, cell: float, min_density: float, min_weeds: int) -> list:
    """Weed index arrays, one per 8-connected component of dense grid cells."""
    from scipy import ndimage  # here: small surveys never need it, and it costs 0.1 s to import

    if len(xy) == 0:
        return []
    lo = xy.min(axis=0)
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    shape = tuple(ij.max(axis=0) + 1)
    counts = np.zeros(shape, dtype=np.int64)
    np.add.at(counts, (ij[:, 0], ij[:, 1]), 1)
    # density over 3 x 3 cells: single cells of a sparse background are often "dense" by
    # chance and would chain the clusters into one field-wide component
    smooth = ndimage.uniform_filter(counts.astype(float), size=3, mode="constant")
    dense = (smooth >= min_density * cell * cell) & (counts > 0)
    labels, n = ndimage.label(dense, structure=np.ones((3, 3), dtype=bool))
    lab = labels[ij[:, 0], ij[:, 1]]
    out = []
    for k in range(1, n + 1):
        members = np.flatnonzero(lab == k)
        if len(members) >= min_weeds:
            out.append(members)
    return out


def reverse_chunk(chunk: np.ndarray) -> np.ndarray:
    """The same poses driven the other way (a Dubins path reversed is a Dubins path)."""
    rev = chunk[::-1].copy()
    rev[:, 2] = wrap_angle(rev[:, 2] + np.pi)
    return rev


def splice(route: np.ndarray, chunks: list[np.ndarray], price) -> np.ndarray:
    """Insert each chunk (poses) into ``route`` (start pose first) at its cheapest gap.

    ``price(q_from, q_to)`` prices joins (arrays of poses). A chunk may also go after the
    last pose. Chunks are inserted one by one, largest first.
    """
    for chunk in sorted(chunks, key=len, reverse=True):
        best = None
        for c in (chunk, reverse_chunk(chunk)):
            head, tail = c[0], c[-1]
            n = len(route)
            if n >= 2:
                add = price(route[:-1], np.broadcast_to(head, (n - 1, 3)))
                add = add + price(np.broadcast_to(tail, (n - 1, 3)), route[1:])
                add = add - price(route[:-1], route[1:])
                g = int(np.argmin(add))
                if best is None or add[g] < best[0]:
                    best = (float(add[g]), g, c)
            end = float(price(route[-1][None], head[None])[0])
            if best is None or end < best[0]:
                best = (end, n - 1, c)
        _, g, c = best
        route = np.vstack([route[: g + 1], c, route[g + 1 :]])
    return route
