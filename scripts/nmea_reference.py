#!/usr/bin/env python3
"""Make tests/data/nmea_reference.csv: every GGA fix of the real gpsd NMEA logs as pynmea2
reads it (time, latitude, longitude, ellipsoidal height = altitude + geoid separation, quality)
joined with the GST of the same time (σ latitude, σ longitude), and the RMC date. Run once;
the fixture is committed and tests/drive_files.rs compares labeler's NMEA reader with it
(Python is not a CI dependency).

    pip install pynmea2
    python3 scripts/nmea_reference.py [NMEA_DIR] > tests/data/nmea_reference.csv
"""

import glob
import os
import sys

import pynmea2


def main():
    d = sys.argv[1] if len(sys.argv) > 1 else "../shared/data/real/nmea"
    print("file,time,date,lat_deg,lon_deg,height_m,quality,sigma_lat_m,sigma_lon_m")
    for path in sorted(glob.glob(os.path.join(d, "*.log"))):
        name = os.path.basename(path)
        gga, gst, date = [], {}, None
        for line in open(path, encoding="ascii", errors="replace"):
            line = line.strip()
            if not line.startswith("$"):
                continue
            try:
                m = pynmea2.parse(line, check=True)
            except pynmea2.ParseError:
                continue
            ty = type(m).__name__
            if ty == "GGA":
                gga.append(m)
            elif ty == "GST":
                gst[m.timestamp] = m
            elif ty == "RMC" and date is None:
                date = m.datestamp
        for m in gga:
            s = gst.get(m.timestamp)
            h = float(m.altitude) + float(m.geo_sep or 0)
            print(
                f"{name},{m.timestamp.isoformat()},{date.isoformat()},{m.latitude:.10f},"
                f"{m.longitude:.10f},{h:.3f},{m.gps_qual},"
                f"{s.std_dev_latitude if s else ''},{s.std_dev_longitude if s else ''}"
            )


main()
