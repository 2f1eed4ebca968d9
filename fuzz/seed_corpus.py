#!/usr/bin/env python3
"""Seed fuzz/corpus/TARGET/ for every fuzz target, reproducibly, from

- the real files in the real-data folder (`$LABELER_REAL_DATA`, or the first argument; default
  ../shared/data/real beside the repository), cut to small valid pieces (a few packets,
  records, lanelets, roads, lines) so that seeds stay under about 64 KB;
- what the tool writes itself: `labeler simulate` (bag and `--layout files` drive folder), run
  from `$LABELER_BIN` when set, else target/release/labeler, else skipped;
- the repository's labeler.toml.

Corpora are git-ignored: real data (some of it non-commercial) never enters the repository.
Missing inputs are skipped with a note on stderr. Usage: python3 fuzz/seed_corpus.py [REAL_DIR]
"""
import json
import os
import pathlib
import shutil
import sqlite3
import struct
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zlib

here = pathlib.Path(__file__).resolve().parent
repo = here.parent
real = pathlib.Path(
    sys.argv[1] if len(sys.argv) > 1 else os.environ.get("LABELER_REAL_DATA", repo.parent / "shared/data/real")
)
corpus = here / "corpus"
LIMIT = 64 * 1024
counts = {}


def seed(target, name, data):
    if isinstance(data, str):
        data = data.encode()
    d = corpus / target
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data)
    counts[target] = counts.get(target, 0) + 1


def src(rel):
    p = real / rel
    if not p.exists():
        print(f"{p} is absent: skipped", file=sys.stderr)
        return None
    return p


def head_lines(text, n, limit=LIMIT):
    out = "".join(text.splitlines(keepends=True)[:n])
    return out[:limit].rsplit("\n", 1)[0] + "\n" if len(out) > limit else out


# ---- pcap / pcapng -----------------------------------------------------------------------


def pcap_records(b):
    """(header bytes, [(record header, frame)]) of a classic little-endian pcap."""
    hdr, recs, o = b[:24], [], 24
    while o + 16 <= len(b):
        incl = struct.unpack_from("<I", b, o + 8)[0]
        recs.append((b[o : o + 16], b[o + 16 : o + 16 + incl]))
        o += 16 + incl
    return hdr, recs


def udp_port(frame):
    # Ethernet + IPv4 (+ UDP): destination port at 14 + IHL + 2.
    if len(frame) < 42 or frame[12:14] != b"\x08\x00":
        return None
    ihl = (frame[14] & 15) * 4
    return struct.unpack_from(">H", frame, 14 + ihl + 2)[0]


def pcapng(hdr, recs):
    linktype = struct.unpack_from("<I", hdr, 20)[0]
    shb = struct.pack("<IIIHHq", 0x0A0D0D0A, 28, 0x1A2B3C4D, 1, 0, -1) + struct.pack("<I", 28)
    idb_body = struct.pack("<HHI", linktype, 0, 65535)
    idb = struct.pack("<II", 1, 20) + idb_body + struct.pack("<I", 20)
    out = shb + idb
    for rh, frame in recs:
        sec, usec, incl, orig = struct.unpack("<IIII", rh)
        ts = sec * 1_000_000 + usec
        pad = frame + b"\0" * (-len(frame) % 4)
        n = 32 + len(pad)
        out += struct.pack("<IIIIIII", 6, n, 0, ts >> 32, ts & 0xFFFFFFFF, len(frame), orig) + pad + struct.pack("<I", n)
    return out


def pcap_seeds(path, tag):
    b = path.read_bytes()
    hdr, recs = pcap_records(b)
    data = [r for r in recs if udp_port(r[1]) == 2368]
    pos = [r for r in recs if udp_port(r[1]) == 8308]
    for k, start in enumerate((0, len(data) // 2)):
        pick = data[start : start + 24] + pos[:3]
        pick.sort(key=lambda r: struct.unpack("<II", r[0][:8]))
        seed("pcap", f"{tag}_{k}.pcap", hdr + b"".join(h + f for h, f in pick))
        seed("pcap", f"{tag}_{k}.pcapng", pcapng(hdr, pick))
    if pos:
        seed("pcap", f"{tag}_position.pcap", hdr + b"".join(h + f for h, f in pos[:8]))
    seed("pcap", f"{tag}_head.pcap", b[: 24 + 3 * 1264])
    return [f[42:] for _, f in data]


# ---- CDR VelodyneScan: keep the first k packets ------------------------------------------


def shrink_scan(msg, k):
    flen = struct.unpack_from("<I", msg, 12)[0]
    o = 16 + flen
    o += -o % 4
    count = struct.unpack_from("<I", msg, o)[0]
    k = min(k, count)
    out = bytearray(msg[: o]) + struct.pack("<I", k)
    p = o + 4
    for _ in range(k):
        p += -p % 4
        p += 8 + 1206
    out += msg[o + 4 : p]
    return bytes(out)


# ---- MCAP writer (unchunked and one uncompressed chunk with indexes and summary) ---------


def rec(op, body):
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def s(x):
    x = x.encode()
    return struct.pack("<I", len(x)) + x


def b32(x):
    return struct.pack("<I", len(x)) + x


def mcap(messages, chunked, topic="/velodyne_packets", schema="velodyne_msgs/msg/VelodyneScan"):
    magic = b"\x89MCAP0\r\n"
    header = rec(0x01, s("ros2") + s("labeler-fuzz-seed"))
    sch = rec(0x03, struct.pack("<H", 1) + s(schema) + s("ros2msg") + b32(b"# fuzz seed\n"))
    chan = rec(0x04, struct.pack("<HH", 1, 1) + s(topic) + s("cdr") + struct.pack("<I", 0))
    msgs = [
        rec(0x05, struct.pack("<HIQQ", 1, i, t, t) + data) for i, (t, data) in enumerate(messages)
    ]
    out = magic + header
    if not chunked:
        out += sch + chan + b"".join(msgs)
        out += rec(0x0F, struct.pack("<I", 0))
        return out + rec(0x02, struct.pack("<QQI", 0, 0, 0)) + magic
    records = sch + chan
    offsets, o = [], len(records)
    for m in msgs:
        offsets.append(o)
        records += m
        o += len(m)
    t0, t1 = messages[0][0], messages[-1][0]
    chunk_start = len(out)
    chunk = rec(0x06, struct.pack("<QQQI", t0, t1, len(records), zlib.crc32(records)) + s("") + struct.pack("<Q", len(records)) + records)
    out += chunk
    mi_start = len(out)
    entries = b"".join(struct.pack("<QQ", t, off) for (t, _), off in zip(messages, offsets))
    mi = rec(0x07, struct.pack("<H", 1) + b32(entries))
    out += mi
    out += rec(0x0F, struct.pack("<I", 0))
    summary_start = len(out)
    summary = sch + chan
    summary += rec(0x0B, struct.pack("<QHIIIIQQ", len(messages), 1, 1, 0, 0, 1, t0, t1) + b32(struct.pack("<HQ", 1, len(messages))))
    summary += rec(
        0x08,
        struct.pack("<QQQQ", t0, t1, chunk_start, len(chunk))
        + b32(struct.pack("<HQ", 1, mi_start))
        + struct.pack("<Q", len(mi))
        + s("")
        + struct.pack("<QQ", len(records), len(records)),
    )
    out += summary
    footer_body_prefix = struct.pack("<QQ", summary_start, 0)
    crc = zlib.crc32(out[summary_start:] + bytes([0x02]) + struct.pack("<Q", 20) + footer_body_prefix)
    out += rec(0x02, footer_body_prefix + struct.pack("<I", crc))
    return out + magic


# ---- maps --------------------------------------------------------------------------------


def osm_subset(path, n):
    root = ET.parse(path).getroot()
    nodes = {e.get("id"): e for e in root.findall("node")}
    ways = {e.get("id"): e for e in root.findall("way")}
    rels = [r for r in root.findall("relation") if any(t.get("v") == "lanelet" for t in r.findall("tag"))]
    keep_rels = rels[:n]
    keep_ways, keep_nodes = [], []
    for r in keep_rels:
        for m in r.findall("member"):
            w = ways.get(m.get("ref"))
            if m.get("type") == "way" and w is not None and w not in keep_ways:
                keep_ways.append(w)
    for w in keep_ways:
        for nd in w.findall("nd"):
            x = nodes.get(nd.get("ref"))
            if x is not None and x not in keep_nodes:
                keep_nodes.append(x)
    out = ET.Element("osm", root.attrib)
    for e in keep_nodes + keep_ways + keep_rels:
        out.append(e)
    xml = ET.tostring(out, encoding="unicode")
    geo = []
    for r in keep_rels:
        bounds = {m.get("role"): ways.get(m.get("ref")) for m in r.findall("member")}
        left, right = bounds.get("left"), bounds.get("right")
        if left is None or right is None:
            continue
        pts = []
        for w, rev in ((left, False), (right, True)):
            ids = [nd.get("ref") for nd in w.findall("nd")]
            for i in reversed(ids) if rev else ids:
                nd = nodes.get(i)
                if nd is not None and nd.get("lat") is not None:
                    pts.append([float(nd.get("lon")), float(nd.get("lat"))])
        if len(pts) >= 3:
            geo.append(pts + [pts[0]])
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + xml, geo


def geojson_of(rings, classes=("road", "dont_care", "sidewalk")):
    feats = []
    for i, ring in enumerate(rings):
        geom = {"type": "Polygon", "coordinates": [ring]} if i % 3 else {"type": "MultiPolygon", "coordinates": [[ring]]}
        feats.append({"type": "Feature", "properties": {"class": classes[i % len(classes)], "id": i}, "geometry": geom})
    return json.dumps({"type": "FeatureCollection", "features": feats})


def xodr_subset(path, first, n):
    tree = ET.parse(path)
    root = tree.getroot()
    roads = root.findall("road")
    for r in roads[:first] + roads[first + n :]:
        root.remove(r)
    for j in root.findall("junction"):
        root.remove(j)
    return ET.tostring(root, encoding="unicode")


# ---- PCD ---------------------------------------------------------------------------------


def pcd_subset(b, k):
    end = b.index(b"DATA binary\n") + len(b"DATA binary\n")
    head = b[:end].decode()
    lines = head.splitlines()
    sizes = counts_ = None
    for l in lines:
        if l.startswith("SIZE"):
            sizes = list(map(int, l.split()[1:]))
        if l.startswith("COUNT"):
            counts_ = list(map(int, l.split()[1:]))
    stride = sum(a * c for a, c in zip(sizes, counts_ or [1] * len(sizes)))
    fixed = [f"WIDTH {k}" if l.startswith("WIDTH") else f"POINTS {k}" if l.startswith("POINTS") else l for l in lines]
    binary = ("\n".join(fixed) + "\n").encode() + b[end : end + k * stride]
    ascii_lines = [l for l in fixed if not l.startswith("DATA")] + ["DATA ascii"]
    fields = [l for l in lines if l.startswith("TYPE")][0].split()[1:]
    rows = []
    for i in range(k):
        o, vals = end + i * stride, []
        for size, t in zip(sizes, fields):
            fmt = {("F", 4): "<f", ("F", 8): "<d", ("U", 1): "<B", ("U", 2): "<H", ("U", 4): "<I", ("I", 1): "<b", ("I", 2): "<h", ("I", 4): "<i"}[(t, size)]
            vals.append(struct.unpack_from(fmt, b, o)[0])
            o += size
        rows.append(" ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in vals))
    return binary, ("\n".join(ascii_lines + rows) + "\n").encode()


# ---- the labeler binary --------------------------------------------------------------------


def simulate(tmp):
    exe = os.environ.get("LABELER_BIN") or str(repo / "target/release/labeler")
    if not pathlib.Path(exe).exists():
        print(f"{exe} is absent (build with cargo build --release, or set LABELER_BIN): simulated seeds skipped", file=sys.stderr)
        return None
    for layout, out in (("bag", "bag"), ("files", "files")):
        subprocess.run(
            [exe, "simulate", "--out", str(tmp / out), "--maps", str(tmp / "maps"), "--duration", "0.2s", "--no-truth", "--layout", layout],
            check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
    return tmp


def main():
    # packet (as before): 4 config bytes, then four records of an 8-byte LE stamp + 1206-byte packet.
    payloads = {}
    for name, tag in [("vlp16_sample.pcap", "vlp16"), ("hdl32e_sample.pcap", "hdl32e"),
                      ("veloview_hdl32e_monterey_1.5s_gprmc.pcap", "monterey"), ("veloview_vlp16_50frames.pcap", "veloview16")]:
        p = src(f"velodyne/{name}")
        if p:
            payloads[tag] = pcap_seeds(p, tag)
    n = 0
    for tag, model in [("vlp16", 1), ("hdl32e", 2)]:
        ps = payloads.get(tag, [])[:32]
        for k in range(0, len(ps), 4):
            for flags in (0, 2):  # as captured / with framing repair
                data = bytes([model, 0, flags, 0])
                for j, pl in enumerate(ps[k : k + 4]):
                    data += struct.pack("<q", 1_700_000_000_000_000_000 + j * 1_300_000) + pl
                seed("packet", f"seed{n:03}", data)
                n += 1

    # db3 / cdr / mcap from the real bag: its first scan cut to a few packets.
    scans = []
    p = src("velodyne/nebula_vlp16_dual.db3")
    if p:
        con = sqlite3.connect(f"file:{p}?mode=ro", uri=True)
        ddl = [r[0] for r in con.execute("SELECT sql FROM sqlite_master WHERE sql IS NOT NULL")]
        topics = con.execute("SELECT * FROM topics").fetchall()
        rows = con.execute("SELECT id, topic_id, timestamp, data FROM messages ORDER BY timestamp").fetchall()
        con.close()
        scans = [(t, shrink_scan(d, 3)) for _, _, t, d in rows]
        for i, (_, m) in enumerate(scans):
            seed("cdr", f"scan{i}", m)
            seed("cdr", f"scan{i}_1", shrink_scan(m, 1))
        for k, keep in enumerate(([0], [0, 1, 2], [3])):
            with tempfile.TemporaryDirectory() as d:
                f = pathlib.Path(d) / "x.db3"
                c = sqlite3.connect(f)
                for stmt in ddl:
                    c.execute(stmt)
                c.executemany(f"INSERT INTO topics VALUES ({','.join('?' * len(topics[0]))})", topics)
                c.executemany("INSERT INTO messages(id, topic_id, timestamp, data) VALUES (?,?,?,?)",
                              [(rows[i][0], rows[i][1], rows[i][2], scans[i][1]) for i in keep])
                c.commit()
                c.close()
                seed("db3", f"nebula_{k}.db3", f.read_bytes())
        # Byte-driven layout of the db3 target (no SQLite magic): schema 0, topic 0 = scans.
        msg = scans[0][1]
        body = bytes([0, 1, 0]) + bytes([0]) + struct.pack("<q", scans[0][0]) + struct.pack("<H", len(msg)) + bytes([0, 0, 0]) + msg
        seed("db3", "built_scan", body)
    if scans:
        seed("mcap", "nebula_unchunked.mcap", mcap(scans[:2], chunked=False))
        seed("mcap", "nebula_chunked.mcap", mcap(scans[:3], chunked=True))
    p = src("velodyne/nebula_vlp16_dual.mcap")
    if p:
        b = p.read_bytes()
        seed("mcap", "nebula_head.mcap", b[:LIMIT])
        seed("mcap", "nebula_tail.mcap", b[:64] + b[-4096:])

    # cdr: VelodynePacket messages (stamp + 1206 bytes) from real payloads.
    for tag, ps in payloads.items():
        for i, pl in enumerate(ps[:2]):
            seed("cdr", f"packet_{tag}{i}", b"\x00\x01\x00\x00" + struct.pack("<iI", 1673400471, 837873222) + pl)

    # Maps: lanelet subsets (OSM), their polygons (GeoJSON), OpenDRIVE road subsets.
    for name in ["lanelet2_mapping_example.osm", "borregasave_lanelet2_map.osm", "autoware_test_utils_road_shoulder_lanelet2_map.osm"]:
        p = src(f"maps/{name}")
        if not p:
            continue
        stem = name.split(".")[0]
        for k in (1, 4, 12):
            xml, rings = osm_subset(p, k)
            if len(xml) <= LIMIT:
                seed("osm", f"{stem}_{k}.osm", xml)
            if rings:
                seed("geojson", f"{stem}_{k}.geojson", geojson_of(rings))
    p = src("maps/BorregasAve.xodr")
    if p:
        for first, n in ((0, 1), (1, 1), (5, 2), (20, 3)):
            x = xodr_subset(p, first, n)
            if len(x) <= 2 * LIMIT:
                seed("opendrive", f"borregas_{first}_{n}.xodr", x)

    # PCD: the real reference cut to a few points (binary and ascii), the repository's fixtures.
    p = src("velodyne/nebula_vlp16_dual_reference.pcd")
    if p:
        for k in (1, 40):
            b, a = pcd_subset(p.read_bytes(), k)
            seed("pcd", f"nebula_{k}_binary.pcd", b)
            seed("pcd", f"nebula_{k}_ascii.pcd", a)
    for f in sorted((repo / "tests/data/pcd").glob("*.pcd")):
        if f.stat().st_size <= LIMIT:
            seed("pcd", f.name, f.read_bytes())

    # NMEA logs: head and a middle piece; the GPRMC of position packets.
    for f in sorted((real / "nmea").glob("*.log")) if (real / "nmea").exists() else []:
        lines = f.read_text(errors="replace").splitlines(keepends=True)
        seed("nmea", f.stem + "_head", "".join(lines[:60]))
        seed("nmea", f.stem + "_mid", "".join(lines[len(lines) // 2 : len(lines) // 2 + 30]))
    for tag in ("monterey", "hdl32e"):
        p = src(f"velodyne/{'veloview_hdl32e_monterey_1.5s_gprmc.pcap' if tag == 'monterey' else 'hdl32e_sample.pcap'}")
        if p:
            _, recs = pcap_records(p.read_bytes())
            texts = [f[42 + 206 : 42 + 512].split(b"\0")[0] for _, f in recs if udp_port(f) == 8308][:20]
            seed("nmea", f"{tag}_gprmc", b"\n".join(texts) + b"\n")

    # CAN: candump log head, DBC (whole, it is small).
    p = src("can/comma2k19_rav4_2018-08-02_seg40.candump.log")
    if p:
        with open(p) as fh:
            lines = [next(fh) for _ in range(2000)]
        seed("candump", "rav4_head", "".join(lines[:400]))
        seed("candump", "rav4_mid", "".join(lines[1000:1300]))
    p = src("can/opendbc_toyota_rav4_2017_pt_generated_2018-08.dbc")
    if p:
        t = p.read_text(errors="replace")
        seed("dbc", "rav4.dbc", t)
        bo = [l for l in t.splitlines(keepends=True)]
        # SPEED first, then KINEMATICS: the target decodes the first two messages.
        for first in ("BO_ 180 ", "BO_ 36 ", "BO_ 170 "):
            i = next((j for j, l in enumerate(bo) if l.startswith(first)), None)
            if i is not None:
                blk = [bo[i]] + [l for l in bo[i + 1 : i + 12] if l.strip().startswith("SG_")]
                seed("dbc", f"rav4_{first.split()[1]}.dbc", 'VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: XXX\n\n' + "".join(blk))

    # Autoware projector info: the real one and the other projector types.
    p = src("maps/autoware_road_shoulder_map_projector_info.yaml")
    if p:
        seed("projector_info", "mgrs.yaml", p.read_bytes())
    origin = "map_origin:\n  latitude: 35.6762\n  longitude: 139.6503\n  altitude: 40.0\n"
    for t in ("LocalCartesianUTM", "TransverseMercator", "LocalCartesian"):
        seed("projector_info", f"{t}.yaml", f"projector_type: {t}\nvertical_datum: WGS84\n{origin}")
    seed("projector_info", "local.yaml", "projector_type: local\n")
    seed("projector_info", "mgrs_nogrid.yaml", "---\nprojector_type: MGRS # from nodes\nvertical_datum: WGS84\n")

    # labeler.toml: whole and section by section.
    cfg = (repo / "labeler.toml").read_text()
    seed("config", "labeler.toml", cfg)
    for i, part in enumerate(cfg.split("\n[")[1:]):
        seed("config", f"section{i:02}.toml", "[" + part)

    # KITTI: 16·n bytes of .bin then 4·n bytes of .label (the kitti target's layout).
    for stem in ("semkitti_seq00_000000", "semkitti_seq00_000001"):
        b, l = src(f"semantickitti/{stem}.bin"), src(f"semantickitti/{stem}.label")
        if b and l:
            bb, lb = b.read_bytes(), l.read_bytes()
            for k, (o, n) in enumerate(((0, 64), (40000 * 16, 1000), (100000 * 16, 3000))):
                seed("kitti", f"{stem}_{k}", bb[o : o + 16 * n] + lb[o // 4 : o // 4 + 4 * n])

    # What the tool writes: simulated bag and drive folder.
    with tempfile.TemporaryDirectory() as d:
        t = simulate(pathlib.Path(d))
        if t:
            for f in t.rglob("*"):
                if not f.is_file():
                    continue
                b = f.read_bytes()
                if f.suffix == ".mcap":
                    seed("mcap", "sim_head.mcap", b[:LIMIT])
                elif f.suffix == ".pcap":
                    hdr, recs = pcap_records(b)
                    pick = recs[:20]
                    seed("pcap", "sim.pcap", hdr + b"".join(h + fr for h, fr in pick))
                    seed("pcap", "sim.pcapng", pcapng(hdr, pick))
                elif f.suffix == ".osm":
                    for k in (1, 3):
                        xml, rings = osm_subset(f, k)
                        if len(xml) <= LIMIT:
                            seed("osm", f"sim_{k}.osm", xml)
                        if rings:
                            seed("geojson", f"sim_{k}.geojson", geojson_of(rings))
                elif f.suffix == ".dbc":
                    seed("dbc", "sim.dbc", b)
                elif f.suffix == ".nmea":
                    seed("nmea", "sim.nmea", b[:LIMIT])
                elif f.name.endswith(".candump.log"):
                    seed("candump", "sim.candump.log", b[:LIMIT])
                elif f.name == "drive.toml":
                    seed("drive_toml", "sim_drive.toml", b)
    seed("drive_toml", "names.toml", 'pcap = "lidar.pcap"\nnmea = "gnss.nmea"\ncandump = "can.log"\ndbc = "car.dbc"\n')
    seed("drive_toml", "pcap_nmea.toml", 'nmea = "pcap"\ncandump = "none"\nnmea_date = "2018-08-02"\ngnss_sigma_m = 0.5\n')
    seed("drive_toml", "offsets.toml", 'nmea_offset_s = -18.0\ncan_offset_s = 0.25\ncan_interface = "can0"\n')
    seed("drive_toml", "empty.toml", "")

    for t in sorted(counts):
        print(f"{t:15} {counts[t]:3} seeds in {corpus / t}")


main()
