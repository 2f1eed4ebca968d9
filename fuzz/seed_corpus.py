#!/usr/bin/env python3
"""Seed fuzz/corpus/packet with real Velodyne payloads (VLP-16, HDL-32E) from the pcap samples
in ../shared/data/real: 4 config bytes, then four records of an 8-byte LE stamp + 1206-byte
packet, the `packet` target's input layout. Without seeds libFuzzer rarely gets past the
packet layout check (coverage 124 edges in 150 s; 393 with these seeds in 120 s)."""
import pathlib
import struct
import sys

here = pathlib.Path(__file__).resolve().parent
real = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else here.parent.parent / "shared/data/real"
out = here / "corpus/packet"
out.mkdir(parents=True, exist_ok=True)


def payloads(path, most=32):
    b = path.read_bytes()
    found, i = [], b.find(b"\xff\xee")
    while i != -1 and len(found) < most:
        if i + 1206 <= len(b):
            found.append(b[i : i + 1206])
        i = b.find(b"\xff\xee", i + 1206)
    return found


n = 0
for name, model in [("vlp16_sample.pcap", 1), ("hdl32e_sample.pcap", 2)]:
    path = real / "velodyne" / name
    if not path.exists():
        print(f"{path} is absent: skipped", file=sys.stderr)
        continue
    ps = payloads(path)
    for k in range(0, len(ps), 4):
        for flags in (0, 2):  # as captured / with framing repair
            data = bytes([model, 0, flags, 0])
            for j, p in enumerate(ps[k : k + 4]):
                data += struct.pack("<q", 1_700_000_000_000_000_000 + j * 1_300_000) + p
            (out / f"seed{n:03}").write_bytes(data)
            n += 1
print(f"{n} seeds in {out}")
