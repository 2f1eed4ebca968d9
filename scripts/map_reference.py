#!/usr/bin/env python3
"""Make tests/data/map_reference.json: GEOS (shapely) road areas and 2,000 random query points
(class, distance to the road edge) for the real Lanelet2 maps, and pyproj checks of Autoware's
projector frames. Run once; the fixture is committed and the tests compare with it (Python is
not a CI dependency).

    pip install shapely pyproj
    python3 scripts/map_reference.py [MAPS_DIR] > tests/data/map_reference.json

Road area: shapely.make_valid per drivable lanelet (subtypes road, highway, play_street,
emergency_lane, crosswalk: labeler's defaults), unary_union, closed by 2.5 cm
(buffer(+0.025).buffer(-0.025)) so seams narrower than 5 cm between lanelets drawn with separate
bounds are not road edges. Metric frame: UTM (WGS 84) of the map centre's zone, as labeler's
default crs; nodes with local_x/local_y in an MGRS square are placed at the square's corner plus
their local coordinates, as Autoware does.
"""

import json
import math
import os
import random
import sys
import xml.etree.ElementTree as ET

import pyproj
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

ROAD = {"road", "highway", "play_street", "emergency_lane", "crosswalk"}
DONT_CARE = {"bus_lane"}
ROWS = "ABCDEFGHJKLMNPQRSTUV"
BANDS = "CDEFGHJKLMNPQRSTUVWX"
COLS = ["ABCDEFGH", "JKLMNPQR", "STUVWXYZ"]


def mgrs_corner(square):
    """(zone, south, E0, N0) of a 100 km square such as 54SUE (AA scheme)."""
    digits = len(square) - 3
    zone = int(square[:digits])
    band, col, row = square[digits:].upper()
    e0 = (COLS[(zone - 1) % 3].index(col) + 1) * 100_000.0
    off = 5 if zone % 2 == 0 else 0
    row_n = ((ROWS.index(row) + 20 - off) % 20) * 100_000.0
    band_i = BANDS.index(band)
    south = band_i < 10
    lat_s = -80.0 + 8.0 * band_i
    utm = pyproj.Proj(proj="utm", zone=zone, south=south, ellps="WGS84")
    _, n_band = utm(3.0 + (zone - 1) * 6 - 180.0, lat_s)
    n0 = row_n
    while n0 < n_band - 100_000.0:
        n0 += 2_000_000.0
    return zone, south, e0, n0


def read(path):
    root = ET.parse(path).getroot()
    nodes, ways, rels = {}, {}, []
    for n in root.findall("node"):
        tags = {t.get("k"): t.get("v") for t in n.findall("tag")}
        nodes[n.get("id")] = (float(n.get("lat", 0)), float(n.get("lon", 0)), tags)
    for w in root.findall("way"):
        ways[w.get("id")] = [nd.get("ref") for nd in w.findall("nd")]
    for r in root.findall("relation"):
        tags = {t.get("k"): t.get("v") for t in r.findall("tag")}
        members = [(m.get("ref"), m.get("role")) for m in r.findall("member")]
        rels.append((r.get("id"), tags, members))
    return nodes, ways, rels


def projector_square(path):
    d = os.path.dirname(path)
    name = os.path.basename(path)
    for f in sorted(os.listdir(d)):
        if f == "map_projector_info.yaml" or (
            f.endswith("_map_projector_info.yaml")
            and name.startswith(f[: -len("_map_projector_info.yaml")] + "_")
        ):
            for line in open(os.path.join(d, f)):
                if line.startswith("mgrs_grid:"):
                    return line.split(":", 1)[1].strip()
    return None


def metric_nodes(path):
    nodes, ways, rels = read(path)
    grid = projector_square(path)
    lats = [v[0] for v in nodes.values()]
    lons = [v[1] for v in nodes.values()]
    # Node lat/lon give the zone and hemisphere (where they are 0, the square does).
    local = any("local_x" in v[2] and ("mgrs_code" in v[2] or grid) for v in nodes.values())
    if local:
        sq = grid or next(v[2]["mgrs_code"][:5] for v in nodes.values() if "mgrs_code" in v[2])
        zone, south, _, _ = mgrs_corner(sq)
    else:
        lat_c = (min(lats) + max(lats)) / 2
        lon_c = (min(lons) + max(lons)) / 2
        zone = int((lon_c + 180) // 6) + 1
        south = lat_c < 0
    epsg = (32700 if south else 32600) + zone
    fwd = pyproj.Transformer.from_crs(4326, epsg, always_xy=True)
    xy = {}
    for k, (lat, lon, tags) in nodes.items():
        if local and "local_x" in tags:
            code = tags.get("mgrs_code", grid)
            digits = len(code) - len(code.lstrip("0123456789"))
            _, _, e0, n0 = mgrs_corner(code[: digits + 3])
            xy[k] = (e0 + float(tags["local_x"]), n0 + float(tags["local_y"]))
        else:
            xy[k] = fwd.transform(lon, lat)
    return xy, ways, rels, epsg


def lanelet_polygon(xy, ways, members):
    left = [m for m, r in members if r == "left"]
    right = [m for m, r in members if r == "right"]
    l = [xy[n] for n in ways[left[0]]]
    r = [xy[n] for n in ways[right[0]]]
    d = math.dist
    if d(l[0], r[-1]) + d(l[-1], r[0]) < d(l[0], r[0]) + d(l[-1], r[-1]):
        r = r[::-1]
    return shapely.make_valid(Polygon(l + r[::-1]))


def reference(path, n_points, seed):
    xy, ways, rels, epsg = metric_nodes(path)
    road, dc = [], []
    for _, tags, members in rels:
        if tags.get("type") != "lanelet":
            continue
        sub = tags.get("subtype", "road")
        if sub in ROAD:
            road.append(lanelet_polygon(xy, ways, members))
        elif sub in DONT_CARE:
            dc.append(lanelet_polygon(xy, ways, members))
    raw = unary_union(road)
    closed = raw.buffer(0.025).buffer(-0.025)
    dcu = unary_union(dc) if dc else None
    inv = pyproj.Transformer.from_crs(epsg, 4326, always_xy=True)
    x0, y0, x1, y1 = closed.bounds
    rng = random.Random(seed)
    edge = closed.boundary
    pts = []
    for k in range(n_points):
        # Half uniform over the box (plus 20 m), half within 3 m of an edge, where it matters.
        if k % 2 == 0:
            p = Point(rng.uniform(x0 - 20, x1 + 20), rng.uniform(y0 - 20, y1 + 20))
        else:
            q = edge.interpolate(rng.uniform(0, edge.length))
            a = rng.uniform(0, 2 * math.pi)
            r = rng.uniform(0, 3.0)
            p = Point(q.x + r * math.cos(a), q.y + r * math.sin(a))
        cls = "road" if closed.covers(p) else (
            "dont_care" if dcu is not None and dcu.covers(p) else "not_road")
        lon, lat = inv.transform(p.x, p.y)
        pts.append([round(lat, 10), round(lon, 10), cls, round(edge.distance(p), 4)])
    return {
        "file": os.path.basename(path),
        "crs": f"EPSG:{epsg}",
        "drivable_lanelets": len(road),
        "road_area_raw_m2": round(raw.area, 3),
        "road_area_closed_m2": round(closed.area, 3),
        "points": pts,
    }


def frames():
    """pyproj placements of Autoware's TransverseMercator, LocalCartesianUTM, LocalCartesian
    frames: [local_x, local_y, ele, lat, lon] per point around an origin."""
    origin = (35.6762, 139.6503, 40.0)
    rng = random.Random(7)
    geo = [(origin[0] + rng.uniform(-0.03, 0.03), origin[1] + rng.uniform(-0.03, 0.03),
            rng.uniform(0, 80)) for _ in range(20)]
    tm = pyproj.Transformer.from_proj(
        4326, f"+proj=tmerc +lat_0={origin[0]} +lon_0={origin[1]} +k=0.9996 +x_0=0 +y_0=0 +ellps=WGS84",
        always_xy=True)
    zone = int((origin[1] + 180) // 6) + 1
    utm = pyproj.Transformer.from_crs(4326, 32600 + zone, always_xy=True)
    ox, oy = utm.transform(origin[1], origin[0])
    enu = pyproj.Transformer.from_pipeline(
        f"+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={origin[0]} +lon_0={origin[1]} +h_0={origin[2]}")
    out = {"origin": list(origin), "TransverseMercator": [], "LocalCartesianUTM": [], "LocalCartesian": []}
    for lat, lon, h in geo:
        x, y = tm.transform(lon, lat)
        out["TransverseMercator"].append([x, y, h, lat, lon])
        e, n = utm.transform(lon, lat)
        out["LocalCartesianUTM"].append([e - ox, n - oy, h, lat, lon])
        e, n, u = enu.transform(lon, lat, h)
        out["LocalCartesian"].append([e, n, u, lat, lon])
    # MGRS squares (north and south): local metres from the square's corner → lat/lon.
    out["MGRS"] = []
    for sq in ["54SUE", "10SEG", "56HLH", "33UUP"]:
        zone, south, e0, n0 = mgrs_corner(sq)
        inv = pyproj.Transformer.from_crs((32700 if south else 32600) + zone, 4326, always_xy=True)
        for _ in range(5):
            x, y = rng.uniform(0, 100_000), rng.uniform(0, 100_000)
            lon, lat = inv.transform(e0 + x, n0 + y)
            out["MGRS"].append([sq, x, y, lat, lon])
    return out


def main():
    d = sys.argv[1] if len(sys.argv) > 1 else "../shared/data/real/maps"
    maps = [reference(os.path.join(d, f), 2000, 21 + k) for k, f in enumerate([
        "lanelet2_mapping_example.osm",
        "autoware_test_utils_road_shoulder_lanelet2_map.osm",
        "borregasave_lanelet2_map.osm"])]
    json.dump({"generator": "scripts/map_reference.py", "shapely": shapely.__version__,
               "pyproj": pyproj.__version__, "maps": maps, "frames": frames()},
              sys.stdout, separators=(",", ":"))
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
