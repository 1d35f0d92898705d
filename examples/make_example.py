"""Regenerate the bundled example survey (examples/pasture/*).

A 70 m x 45 m pasture near Zagreb with dock (Rumex) weeds: four patches and scattered plants,
most surveyed by RTK (sigma 2 cm), some by a drone (sigma 5-12 cm), one fix too uncertain to
reach. Deterministic: `python examples/make_example.py` rewrites the same files.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from mission.geo import EnuFrame, Origin

ORIGIN = Origin(45.80412, 15.96534, 120.0)
HERE = Path(__file__).parent / "pasture"
FIELD_ENU = [(0.0, 0.0), (70.0, 0.0), (72.0, 44.0), (-1.0, 45.0)]
TREE_ENU = [(45.0, 24.0), (49.0, 23.0), (50.5, 27.0), (46.5, 29.0), (44.0, 27.0)]


def weeds(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    patches = [
        ((15.0, 12.0), 2.0, 30),
        ((52.0, 12.0), 3.0, 35),
        ((25.0, 33.0), 1.5, 20),
        ((60.0, 36.0), 2.5, 25),
    ]
    pts = [rng.normal(c, s, size=(n, 2)) for c, s, n in patches]
    pts.append(np.column_stack([rng.uniform(5, 65, 40), rng.uniform(5, 40, 40)]))
    xy = np.vstack(pts)
    sigma = np.full(len(xy), 0.02)
    drone = rng.random(len(xy)) < 0.25
    sigma[drone] = rng.uniform(0.05, 0.12, drone.sum())
    sigma[7] = 0.2  # r_i = 0.3 - 0.05 - 0.4 < 0: listed unreachable
    return xy, sigma


def main() -> None:
    rng = np.random.default_rng(20260613)
    xy, sigma = weeds(rng)
    tree = np.array(TREE_ENU)
    keep = np.array([not (44.0 <= x <= 50.5 and 23.0 <= y <= 29.0) for x, y in xy])
    xy, sigma = xy[keep], sigma[keep]
    frame = EnuFrame(ORIGIN)
    lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
    HERE.mkdir(exist_ok=True)
    with open(HERE / "survey.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "lat", "lon", "sigma"])
        for i in range(len(xy)):
            w.writerow([f"R{i + 1:03d}", f"{lat[i]:.9f}", f"{lon[i]:.9f}", f"{sigma[i]:.3f}"])

    def ring(points: np.ndarray) -> list[list[float]]:
        la, lo, _ = frame.to_geodetic(points[:, 0], points[:, 1])
        coords = [[round(float(b), 9), round(float(a), 9)] for a, b in zip(la, lo, strict=True)]
        return coords + [coords[0]]

    field = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"name": "pasture"},
                "geometry": {"type": "Polygon", "coordinates": [ring(np.array(FIELD_ENU))]},
            }
        ],
    }
    (HERE / "field.geojson").write_text(json.dumps(field, indent=1) + "\n")
    obstacles = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"name": "oak tree"},
                "geometry": {"type": "Polygon", "coordinates": [ring(tree)]},
            }
        ],
    }
    (HERE / "obstacles.geojson").write_text(json.dumps(obstacles, indent=1) + "\n")
    print(f"wrote {len(xy)} weeds to {HERE}")


if __name__ == "__main__":
    main()
