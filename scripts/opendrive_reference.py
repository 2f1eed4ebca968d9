#!/usr/bin/env python3
"""Reference lane polygons of an OpenDRIVE map from an independent reader (PyPI pyxodr 0.x with
shapely 2), for tests/fixtures/borregasave_xodr_reference.csv.

Each lane of each lane section becomes its outer boundary plus the reversed inner boundary
(pyxodr samples at 0.1 m), repaired with make_valid; lanes are unioned per class with the
default type -> class mapping of labeler.toml. Writes the road area and 2,000 seeded random
points within 10 m of the road (xodr inertial x/y, metres) with their class and signed distance
to the road edge. Not a CI dependency: run once, commit the CSV.

    python3 -m venv /tmp/v && /tmp/v/bin/pip install pyxodr
    /tmp/v/bin/python scripts/opendrive_reference.py BorregasAve.xodr > tests/fixtures/borregasave_xodr_reference.csv
"""
import sys

import numpy as np
import shapely
from pyxodr.road_objects.network import RoadNetwork
from shapely.geometry import Point, Polygon

ROAD = {"driving", "entry", "exit", "onRamp", "offRamp", "connectingRamp", "bidirectional"}
DONT_CARE = {"bus", "taxi", "HOV", "tram", "rail"}


def main(path):
    net = RoadNetwork(path, resolution=0.1)
    road, dc = [], []
    lanes = 0
    for r in net.get_roads(include_connecting_roads=True):
        for sec in r.lane_sections:
            for side in (sec.left_lanes, sec.right_lanes):
                inner = sec.get_offset_line(get_z=False)
                for lane in side:
                    outer = lane.boundary_line[:, :2]
                    ring = np.vstack([outer, inner[::-1, :2]])
                    inner = outer
                    t = lane.type or "none"
                    if t not in ROAD and t not in DONT_CARE:
                        continue
                    poly = shapely.make_valid(Polygon(ring))
                    lanes += 1
                    (road if t in ROAD else dc).append(poly)
    road_u = shapely.unary_union(road)
    dc_u = shapely.unary_union(dc) if dc else Polygon()
    minx, miny, maxx, maxy = road_u.bounds
    rng = np.random.default_rng(21)
    near = road_u.buffer(10.0)
    edge = road_u.boundary
    print(f"# road_area_m2={road_u.area:.3f} lanes={lanes} reader=pyxodr resolution=0.1")
    print("x_m,y_m,class,signed_distance_m")
    n = 0
    while n < 2000:
        x = rng.uniform(minx - 10, maxx + 10)
        y = rng.uniform(miny - 10, maxy + 10)
        p = Point(x, y)
        if not near.contains(p):
            continue
        inside = road_u.contains(p)
        cls = "road" if inside else ("dont_care" if dc_u.contains(p) else "not_road")
        d = edge.distance(p) * (1 if inside else -1)
        print(f"{x:.4f},{y:.4f},{cls},{d:.4f}")
        n += 1


if __name__ == "__main__":
    main(sys.argv[1])
