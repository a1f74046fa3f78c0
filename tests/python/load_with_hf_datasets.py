#!/usr/bin/env python3
"""Loads a synthgen dataset with Hugging Face `datasets`, the two ways its users will, and
checks what comes back against dataset.json and the split files:

- `datasets.load_dataset(DIR)`, which reads the dataset card (README.md) that `synthgen
  index` and `synthgen split` write: its splits and its columns;
- `datasets.load_dataset("webdataset", data_files=..., features=...)` with the card's columns.

Every row is checked: its key, labels, image sizes and point array shapes. It also says
which optional per-sequence fields (sleeve, sky, map, plate) the first shard lacks while a
later shard has them: `datasets` infers a schema without a card from the first shard's
first samples, so those fields are where a card-less load breaks.

    python tests/python/load_with_hf_datasets.py DATASET_DIR

Needs: datasets pillow (pip), and read_webdataset.py beside it (its checks).
"""

import json
import os
import sys

import datasets

from read_webdataset import check, load_index


def shard_lists(root):
    """{split: its wids entries, "path" resolved} from splits/*.json, or train = the index."""
    splits_dir = os.path.join(root, "splits")
    names = sorted(f[:-5] for f in os.listdir(splits_dir) if f.endswith(".json")) if os.path.isdir(splits_dir) else []
    if not names:
        return {"train": load_index(os.path.join(root, "shardindex.json"))}
    return {name: load_index(os.path.join(splits_dir, name + ".json")) for name in names}


def optional_fields(labels):
    """The per-sequence fields a sample may lack, and whether it has each."""
    scene = labels["scene"]
    return {
        "scene.sleeve": scene["sleeve"] is not None,
        "scene.plate": scene["plate"] is not None,
        "scene.environment.hdri": scene["environment"]["hdri"] is not None,
        "scene.environment.sky": scene["environment"]["sky"] is not None,
    }


def check_rows(split, rows, expected_rows, manifest, sizes):
    vertices = manifest["templates"].get("vertices_per_hand", 4023)
    check(len(rows) == expected_rows, f"{split}: {len(rows)} rows, the split files list {expected_rows}")
    for row in rows:
        key, labels = row["__key__"], row["json"]
        check(key == f"s{labels['sequence']:06d}f{labels['frame']:04d}", f"{split}: row {key} holds the labels of {labels['sequence']}/{labels['frame']}")
        for member in manifest["members"]:
            check(row[member] is not None, f"{split} {key}: {member} is missing")
            if member.endswith(".png") or member.endswith(".jpg"):
                camera = int(member[3 : member.index(".")])
                check(row[member].size == sizes[camera], f"{split} {key} {member}: {row[member].size}, the labels say {sizes[camera]}")
        for member, rows_per_hand in (("verts.npy", vertices), ("joints.npy", 21)):
            points = row[member]
            check(len(points) == 2 and all(len(h) == rows_per_hand and all(len(p) == 3 for p in h) for h in points), f"{split} {key}: {member} is not [2, {rows_per_hand}, 3]")


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    root = sys.argv[1]
    with open(os.path.join(root, "dataset.json")) as f:
        manifest = json.load(f)
    lists = shard_lists(root)

    loaded = datasets.load_dataset(root)
    check(sorted(loaded.keys()) == sorted(lists), f"load_dataset(DIR) has splits {sorted(loaded.keys())}, the dataset {sorted(lists)}")
    features = loaded[next(iter(lists))].features
    sizes = None
    for split, entries in lists.items():
        rows = loaded[split]
        if sizes is None:
            sizes = [(c["width"], c["height"]) for c in rows[0]["json"]["cameras"]]
        check_rows(split, rows, sum(e["nsamples"] for e in entries), manifest, sizes)

    data_files = {split: [e["path"] for e in entries] for split, entries in lists.items()}
    direct = datasets.load_dataset("webdataset", data_files=data_files, features=features)
    for split, entries in lists.items():
        check(direct[split]["__key__"] == loaded[split]["__key__"], f"{split}: load_dataset('webdataset', ...) gives other rows than load_dataset(DIR)")

    # Which optional fields the first shard lacks and a later one has.
    first_shard = os.path.basename(min(e["path"] for entries in lists.values() for e in entries))
    first, later = {}, {}
    for split in lists:
        for row in loaded[split]:
            target = first if os.path.basename(row["__url__"]) == first_shard else later
            for field, has in optional_fields(row["json"]).items():
                target[field] = target.get(field, False) or has
    gaps = sorted(f for f in later if later[f] and not first.get(f, False))
    total = sum(len(loaded[s]) for s in lists)
    print(f"OK: {total} rows in splits {', '.join(f'{s} ({len(loaded[s])})' for s in sorted(lists))}")
    print(f"set in later shards, absent from the first: {', '.join(gaps) if gaps else 'none'}")


if __name__ == "__main__":
    main()
