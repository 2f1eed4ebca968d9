"""Checks `labeler_dataset.LabelerDataset` against the dataset's own per-scan `.npy` files and
split lists (written by other code paths of labeler). Usage: python3 test_labeler_dataset.py
DATASET_DIR. Exits non-zero on the first mismatch; the torch part is skipped, with a message,
when torch is not installed."""

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from labeler_dataset import CHANNELS, LabelerDataset  # noqa: E402


def main(ds: str) -> None:
    manifest = json.load(open(os.path.join(ds, "manifest.json")))
    channels = ["range_m", "intensity", "z_m", "valid"]
    parts = {}
    for split in ("train", "val"):
        d = LabelerDataset(ds, split=split, channels=channels)
        want = open(os.path.join(ds, "splits", f"{split}.txt")).read().split()
        got = [d.meta(i)["name"] for i in range(len(d))]
        assert sorted(got) == sorted(want), (split, got, want)
        parts[split] = d
    buffered = manifest["split"].get("buffer_scans", 0)
    assert len(parts["train"]) + len(parts["val"]) + buffered == manifest["scans"]
    everything = LabelerDataset(ds, split=None, channels=channels)
    assert len(everything) == manifest["scans"]
    checked = 0
    for d in parts.values():
        for i in range(len(d)):
            x, p_road, ignore = d[i]
            img = np.load(os.path.join(ds, "scans", d.meta(i)["name"] + ".npy"))
            assert x.shape == (len(channels),) + img.shape[:2], x.shape
            assert x.dtype == np.float32
            for k, c in enumerate(channels):
                assert np.array_equal(x[k], img[..., CHANNELS.index(c)]), c
            assert np.array_equal(p_road, img[..., CHANNELS.index("p_road")])
            assert np.array_equal(ignore, img[..., CHANNELS.index("ignore")])
            checked += 1
    # Negative index and out of range.
    assert np.array_equal(everything[-1][0], everything[len(everything) - 1][0])
    try:
        everything[len(everything)]
        raise AssertionError("no IndexError past the end")
    except IndexError:
        pass
    try:
        LabelerDataset(ds, channels=["no_such_channel"])
        raise AssertionError("no ValueError for an unknown channel")
    except ValueError as e:
        assert "no_such_channel" in str(e)
    print(f"loader: {checked} scans match their .npy files")
    try:
        import torch
        from torch.utils.data import DataLoader
    except ImportError:
        print("loader: torch not installed, DataLoader part skipped")
        return
    loader = DataLoader(everything, batch_size=2, shuffle=False)
    x, p_road, ignore = next(iter(loader))
    assert isinstance(x, torch.Tensor) and x.shape[0] == min(2, len(everything))
    assert x.shape[1:] == (len(channels), everything.rows, everything.cols)
    print("loader: torch DataLoader batches", tuple(x.shape))


if __name__ == "__main__":
    main(sys.argv[1])
