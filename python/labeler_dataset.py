"""PyTorch `Dataset` over a labeler dataset (`out/<dataset>/dataset.parquet`, or the
partitioned layout's `out/<dataset>/dataset/part-*.parquet`).

One item per labelled scan: the chosen channels as a float32 array (C, H, W), plus the soft
label P(road) and the ignore mask as (H, W) arrays, read from the Parquet file memory-mapped
through pyarrow, one row group at a time (the last one is cached, so sequential access reads
each group once). Needs numpy and pyarrow; torch only to subclass its `Dataset` (without
torch the class works the same as a plain sequence, e.g. for numpy pipelines).

    from labeler_dataset import LabelerDataset
    train = LabelerDataset("out/dataset", split="train", channels=["range_m", "intensity"])
    x, p_road, ignore = train[0]        # (2, 32, 1800), (32, 1800), (32, 1800)

Column layout: schemas/dataset.md.
"""

from __future__ import annotations

import os
from typing import Optional, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

try:  # torch is optional
    from torch.utils.data import Dataset as _Base
except ImportError:  # pragma: no cover - exercised where torch is absent
    _Base = object

#: Image channels of a labelled scan, in file order.
CHANNELS = (
    "x_m",
    "y_m",
    "z_m",
    "intensity",
    "range_m",
    "azimuth_deg",
    "elevation_deg",
    "valid",
    "time_offset_us",
    "p_road",
    "ground",
    "ignore",
)

#: Per-scan metadata columns returned by `LabelerDataset.meta`.
META = (
    "name",
    "recording",
    "scan_index",
    "stamp_ns",
    "east_m",
    "north_m",
    "up_m",
    "yaw_rad",
    "sigma_b_m",
    "split",
)


class LabelerDataset(_Base):
    """Scans of `dataset.parquet` (a dataset folder or the file itself).

    split: "train", "val", "buffer" (left out of both by the split's buffer) or None (all
    scans), from the file's `split` column.
    channels: input channels by name (any of `CHANNELS`), stacked in that order.
    transform: optional callable applied to (x, p_road, ignore) before returning.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        split: Optional[str] = "train",
        channels: Sequence[str] = ("x_m", "y_m", "z_m", "intensity", "range_m"),
        transform=None,
    ):
        path = os.fspath(path)
        files = [path]
        if os.path.isdir(path):
            single = os.path.join(path, "dataset.parquet")
            parts = os.path.join(path, "dataset")
            if os.path.isdir(parts) and not os.path.exists(single):
                # The partitioned layout: one file per recording.
                files = sorted(
                    os.path.join(parts, f) for f in os.listdir(parts) if f.endswith(".parquet")
                )
            else:
                files = [single]
        unknown = [c for c in channels if c not in CHANNELS]
        if unknown:
            raise ValueError(f"unknown channel(s) {unknown}; expected some of {list(CHANNELS)}")
        if split not in ("train", "val", "buffer", None):
            raise ValueError(f"split must be 'train', 'val', 'buffer' or None, found {split!r}")
        self.path = path
        self.channels = list(channels)
        self.transform = transform
        self._files = [pq.ParquetFile(f, memory_map=True) for f in files]
        if not self._files:
            raise ValueError(f"{path}: no Parquet file")
        kv = self._files[0].metadata.metadata or {}  # the file's key-value metadata
        try:
            self.rows = int(kv[b"labeler.rows"])
            self.cols = int(kv[b"labeler.cols"])
        except KeyError as e:
            raise ValueError(f"{files[0]}: not a labeler dataset (no {e.args[0].decode()} metadata)")
        metas = [f.read(columns=list(META)) for f in self._files]
        meta = pa.concat_tables(metas)
        self._meta = meta
        # (file, row group, row within it) of every selected scan, in file order.
        where = []
        for fi, f in enumerate(self._files):
            for g in range(f.num_row_groups):
                where.extend((fi, g, r) for r in range(f.metadata.row_group(g).num_rows))
        splits = np.asarray(meta["split"].to_pylist())
        rows = np.arange(len(splits)) if split is None else np.flatnonzero(splits == split)
        self._index = [where[r] for r in rows.tolist()]
        self._rows = rows
        self._cached = (None, None)

    def __len__(self) -> int:
        return len(self._index)

    def meta(self, i: int) -> dict:
        """Metadata of item `i` (name, recording, pose, σ_b, split)."""
        r = int(self._rows[i])
        return {c: self._meta[c][r].as_py() for c in META}

    def _group(self, fi: int, g: int):
        if self._cached[0] != (fi, g):
            cols = list(dict.fromkeys(self.channels + ["p_road", "ignore"]))
            self._cached = ((fi, g), self._files[fi].read_row_group(g, columns=cols))
        return self._cached[1]

    def _plane(self, table, name: str, row: int) -> np.ndarray:
        values = table[name][row].values  # FixedSizeList scalar → float32 array, no copy
        return np.asarray(values, dtype=np.float32).reshape(self.rows, self.cols)

    def __getitem__(self, i: int):
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"scan {i} out of range for {len(self)} scans")
        fi, g, row = self._index[i]
        t = self._group(fi, g)
        x = np.stack([self._plane(t, c, row) for c in self.channels])
        p_road = self._plane(t, "p_road", row)
        ignore = self._plane(t, "ignore", row)
        item = (x, p_road, ignore)
        return self.transform(*item) if self.transform else item
