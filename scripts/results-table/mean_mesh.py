#!/usr/bin/env python3
"""The reference row of the results table: MPVE (mm) of predicting the training split's mean
mesh for every test sample. A network below it has learnt something about the input.

    python3 scripts/results-table/mean_mesh.py DATASET_DIR    (needs numpy)
"""

import io
import json
import os
import sys
import tarfile

import numpy as np


def split_vertices(root, split):
    """Every sample's `verts.npy` ([2, V, 3], metres) of a split, stacked."""
    with open(os.path.join(root, "splits", f"{split}.json")) as f:
        shards = json.load(f)["shardlist"]
    out = []
    for shard in shards:
        with tarfile.open(os.path.normpath(os.path.join(root, "splits", shard["url"]))) as tar:
            for member in tar.getmembers():
                if member.name.endswith(".verts.npy"):
                    out.append(np.load(io.BytesIO(tar.extractfile(member).read())))
    return np.stack(out).astype(np.float64)


def main():
    root = sys.argv[1]
    train, test = split_vertices(root, "train"), split_vertices(root, "test")
    errors = np.linalg.norm(test - train.mean(axis=0), axis=-1)  # [S, 2, V]
    report = {
        "train_samples": len(train),
        "test_samples": len(test),
        "mpve_mm": 1000 * errors.mean(),
        "mpve_left_mm": 1000 * errors[:, 0].mean(),
        "mpve_right_mm": 1000 * errors[:, 1].mean(),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
