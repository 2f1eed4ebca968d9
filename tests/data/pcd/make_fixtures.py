"""Writes cloud_binary.pcd and cloud_binary_compressed.pcd: the same 300 points through pypcd4
1.5.1, whose binary_compressed writer uses liblzf (python-neo-lzf), an encoder independent of
the reader under test (tests/pcd_formats.rs). Run: pip install pypcd4==1.5.1 && python3 make_fixtures.py
"""
import numpy as np
from pypcd4 import Encoding, PointCloud

rng = np.random.default_rng(5)
n = 300
x = rng.normal(0, 20, n).astype(np.float32)
y = rng.normal(0, 20, n).astype(np.float32)
z = rng.normal(-1.5, 0.5, n).astype(np.float32)
intensity = rng.integers(0, 256, n).astype(np.uint8)
ring = (np.arange(n) % 32).astype(np.uint16)
t = (np.arange(n) * 1e-5).astype(np.float64)
label = rng.integers(-5, 5, n).astype(np.int32)
pc = PointCloud.from_points(
    [x, y, z, intensity, ring, t, label],
    ("x", "y", "z", "intensity", "ring", "t", "label"),
    (np.float32, np.float32, np.float32, np.uint8, np.uint16, np.float64, np.int32),
)
pc.save("cloud_binary_compressed.pcd", encoding=Encoding.BINARY_COMPRESSED)
pc.save("cloud_binary.pcd", encoding=Encoding.BINARY)
