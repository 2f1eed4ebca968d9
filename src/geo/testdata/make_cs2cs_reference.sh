#!/usr/bin/env bash
# Regenerates cs2cs_reference.txt, the reference table of src/geo/crosscheck.rs, with PROJ's
# cs2cs (Debian proj-bin; the committed table was made with PROJ 9.1.1 and Debian proj-data 1.12,
# no extra grids, PROJ_NETWORK off). For each CRS: a 10 x 10 grid of cell centres over a lat/lon
# box (the CRS's area of use from `projinfo`, or the box given below), projected with
#   cs2cs -f %.6f EPSG:4326 <crs>          (lat lon -> E N)
# (columns swapped to E N where the CRS's axes are N E) and the printed E N projected back with
#   cs2cs -f %.12f <crs> EPSG:4326         (E N -> lat lon)
# Run from anywhere: bash src/geo/testdata/make_cs2cs_reference.sh > src/geo/testdata/cs2cs_reference.txt
set -euo pipefail

bbox() { # EPSG area of use as "south west north east"
  projinfo "$1" -o PROJJSON -q | python3 -c 'import json,sys; b=json.load(sys.stdin)["bbox"]; print(b["south_latitude"], b["west_longitude"], b["north_latitude"], b["east_longitude"])'
}

northing_first() { # 1 if the CRS's first axis is the northing (e.g. EPSG:6677, EPSG:3006)
  projinfo "$1" -o PROJJSON -q | python3 -c 'import json,sys; a=json.load(sys.stdin)["coordinate_system"]["axis"]; print(int(a[0]["direction"] == "north"))'
}

emit() { # name definition "south west north east" k
  local name=$1 def=$2 box=$3 k=${4:-4}
  echo "@ $name | $def | $box | $k"
  local -a fwd inv
  local swap=0
  if [[ $def == +* ]]; then
    read -r -a d <<<"$def"
    fwd=(EPSG:4326 +to "${d[@]}")
    inv=("${d[@]}" +to EPSG:4326)
  else
    fwd=(EPSG:4326 "$def")
    inv=("$def" EPSG:4326)
    swap=$(northing_first "$def")
  fi
  local pts
  pts=$(awk -v b="$box" -v k="$k" 'BEGIN { split(b, v, " "); s=v[1]; w=v[2]; n=v[3]; e=v[4];
      for (i = 0; i < k; i++) for (j = 0; j < k; j++)
        printf "%.10f %.10f\n", s + (n - s) * (i + 0.5) / k, w + (e - w) * (j + 0.5) / k }')
  local en
  # Columns are always E N (cs2cs writes the CRS's own axis order, N E for some).
  en=$(cs2cs -f %.6f "${fwd[@]}" <<<"$pts" | awk -v s="$swap" '{ if (s == 1) print $2, $1; else print $1, $2 }')
  paste -d ' ' <(echo "$pts") <(echo "$en") \
    <(awk -v s="$swap" '{ if (s == 1) print $2, $1; else print $1, $2 }' <<<"$en" | cs2cs -f %.12f "${inv[@]}" | awk '{print $1, $2}')
}

echo "# Reference table for src/geo/crosscheck.rs, made by make_cs2cs_reference.sh beside it with"
echo "# $(cs2cs 2>&1 | head -1 | sed 's/ at .*//') (Debian proj-bin, proj-data $(dpkg-query -W -f '${Version}' proj-data 2>/dev/null || echo '?'))."
echo "# '@ name | definition | south west north east | k' opens a CRS (k x k grid); each line is"
echo "# lat lon (WGS 84, degrees) E N (cs2cs -f %.6f) lat lon (cs2cs -f %.12f of that E N back)."

for c in 32631 32754 25832 26910 2154 3946 6677; do
  emit "EPSG:$c" "EPSG:$c" "$(bbox EPSG:$c)" 10
done
for c in 32654 32610 25830 26917 3942 3943 3944 3945 3947 3948 3949 3950 7856 3006 6346 2157 3812 3067; do
  emit "EPSG:$c" "EPSG:$c" "$(bbox EPSG:$c)"
done
# British National Grid over the area of OSGB36 to WGS 84 (6), the Helmert PROJ uses there.
emit "EPSG:27700" "EPSG:27700" "49.79 -8.82 60.94 1.92" 10
# labeler::geo::local_tmerc at three origins, +-0.5 deg around them.
for o in "48.7 2.2" "35.6812 139.7671" "-33.8688 151.2093"; do
  read -r la lo <<<"$o"
  def=$(printf '+proj=tmerc +lat_0=%.9f +lon_0=%.9f +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs +type=crs' "$la" "$lo")
  emit "local $la $lo" "$def" "$(awk -v a="$la" -v o="$lo" 'BEGIN { print a - 0.5, o - 0.5, a + 0.5, o + 0.5 }')" 10
done
# MGRS squares (labeler::geo::mgrs_tmerc), boxes a little larger than the squares.
emit "mgrs:54SUE" "+proj=tmerc +lat_0=0 +lon_0=141 +k=0.9996 +x_0=200000 +y_0=-3900000 +datum=WGS84 +units=m +no_defs +type=crs" "35.2 138.75 36.15 139.95" 10
emit "mgrs:56HLH" "+proj=tmerc +lat_0=0 +lon_0=153 +k=0.9996 +x_0=200000 +y_0=3800000 +datum=WGS84 +units=m +no_defs +type=crs" "-34.3 150.75 -33.3 151.9"
# PROJ strings of the built-in families: explicit Helmert (7 and 3 parameters), ellipsoid only,
# one-parallel Lambert conic.
emit "bng-towgs84" "+proj=tmerc +lat_0=49 +lon_0=-2 +k=0.9996012717 +x_0=400000 +y_0=-100000 +ellps=airy +towgs84=446.448,-125.157,542.06,0.15,0.247,0.842,-20.489 +units=m +no_defs +type=crs" "49.79 -8.82 60.94 1.92" 10
emit "utm32-intl-towgs84" "+proj=utm +zone=32 +ellps=intl +towgs84=-87,-98,-121 +units=m +no_defs +type=crs" "38 6 56 12"
emit "utm33-grs80" "+proj=utm +zone=33 +ellps=GRS80 +units=m +no_defs +type=crs" "40 12 60 18"
emit "lcc-1sp" "+proj=lcc +lat_1=49 +lat_0=49 +lon_0=3 +k_0=0.999 +x_0=700000 +y_0=6600000 +ellps=GRS80 +units=m +no_defs +type=crs" "43 -4 51 9" 10
