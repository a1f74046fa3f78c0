#!/usr/bin/env python3
"""Reads a synthgen dataset with the PyPI `webdataset` package, the way PyTorch users will,
and checks it against dataset_spec/SPEC.md: the index (wids layout, sizes, MD5s), every
sample's members, array shapes/dtypes/finiteness, images, masks, depth and JSON labels, and
the split files. Exits non-zero with a message naming the shard and key on any mismatch.

    python tests/python/read_webdataset.py DATASET_DIR [--wids]

Needs: webdataset numpy pillow OpenEXR (pip). `--wids` also loads the index with
`wids.ShardListDataset`; the `wids` package imports torch, so it is opt-in.
"""

import argparse
import hashlib
import io
import json
import os
import sys

import numpy as np
import OpenEXR
import webdataset as wds
from PIL import Image

HANDS, JOINTS = 2, 21


def fail(message):
    """Exits naming the script that runs (this one, or one that imports these checks)."""
    sys.exit(f"{os.path.basename(sys.argv[0])}: {message}")


def check(condition, message):
    if not condition:
        fail(message)


def md5_of(path):
    digest = hashlib.md5()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def load_index(path):
    """A wids shard index; returns its entries with urls resolved as wids does
    (relative to the directory of the index file)."""
    with open(path) as f:
        index = json.load(f)
    check(index.get("__kind__") == "wids-shard-index-v1", f"{path}: __kind__ is {index.get('__kind__')!r}")
    check(index.get("wids_version") == 1, f"{path}: wids_version is {index.get('wids_version')!r}")
    base = os.path.dirname(path)
    for entry in index["shardlist"]:
        for field in ("url", "nsamples", "filesize", "md5sum"):
            check(field in entry, f"{path}: shard entry {entry} has no {field}")
        entry["path"] = os.path.normpath(os.path.join(base, entry["url"]))
    return index["shardlist"]


def pil_unconverted(data):
    """Opens a PNG/JPEG as PIL does, keeping its own mode: webdataset's "pil" decoder would
    convert every image, masks included, to RGB."""
    image = Image.open(io.BytesIO(data))
    image.load()
    return image


def check_points(sample, member, per_hand, where):
    array = sample[member]
    check(isinstance(array, np.ndarray), f"{where}: {member} did not decode to an array")
    check(array.dtype == np.float32, f"{where}: {member} dtype {array.dtype}, expected float32")
    check(array.shape == (HANDS, per_hand, 3), f"{where}: {member} shape {array.shape}")
    check(np.isfinite(array).all(), f"{where}: {member} has non-finite values")


def check_camera(sample, camera, rgb_member, where):
    rgb = sample[rgb_member]
    check(rgb.mode == "RGB", f"{where}: {rgb_member} mode {rgb.mode}, expected RGB")
    mask = sample[f"cam{camera}.mask.png"]
    check(mask.mode == "L", f"{where}: cam{camera}.mask.png mode {mask.mode}, expected L")
    check(mask.size == rgb.size, f"{where}: mask size {mask.size} != RGB size {rgb.size}")
    values = set(np.unique(np.asarray(mask)).tolist())
    check(values <= {0, 1, 2, 3, 4, 5}, f"{where}: mask values {sorted(values)}")
    exr = OpenEXR.File(io.BytesIO(sample[f"cam{camera}.depth.exr"]), separate_channels=True)
    channels = exr.channels()
    check(list(channels) == ["Z"], f"{where}: depth channels {list(channels)}, expected ['Z']")
    depth = channels["Z"].pixels
    check(depth.dtype == np.float32, f"{where}: depth dtype {depth.dtype}")
    check(depth.shape == (rgb.size[1], rgb.size[0]), f"{where}: depth shape {depth.shape}, RGB {rgb.size}")
    check(np.isfinite(depth).all() and (depth >= 0).all(), f"{where}: depth has negative or non-finite values")


def check_projection(joints, cam, where):
    """The keypoints' pixels are the joints projected with K, T_cam_world and the distortion
    model exactly as SPEC.md writes them."""
    K, T = np.asarray(cam["K"]), np.asarray(cam["T_cam_world"])
    points = joints.reshape(-1, 3).astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    x, y, z = points.T
    if cam["distortion"] == "pinhole":
        seen = z > 0
        u, v = K[0, 0] * x / np.where(seen, z, 1) + K[0, 2], K[1, 1] * y / np.where(seen, z, 1) + K[1, 2]
    else:
        rho = np.hypot(x, y)
        theta = np.arctan2(rho, z)
        seen = theta <= np.radians(cam["fov_max_deg"]) / 2
        s = np.where(rho > 0, theta / np.where(rho > 0, rho, 1), 0)
        u, v = K[0, 2] + K[0, 0] * s * x, K[1, 2] + K[1, 1] * s * y
    labelled = [p for hand in cam["keypoints_2d"] for p in hand]
    for i, p in enumerate(labelled):
        check((p is None) == (not seen[i]), f"{where}: keypoint {i} is {p}, but it is {'' if seen[i] else 'not '}in front of the camera")
        if p is not None:
            check(abs(p[0] - u[i]) < 1e-2 and abs(p[1] - v[i]) < 1e-2, f"{where}: keypoint {i} at {p}, projecting the joint gives {(u[i], v[i])}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset")
    parser.add_argument("--wids", action="store_true", help="also load the index with wids (needs torch)")
    args = parser.parse_args()
    root = args.dataset

    with open(os.path.join(root, "dataset.json")) as f:
        manifest = json.load(f)
    check(manifest["spec_version"] == 8, f"spec_version {manifest['spec_version']}")
    members = manifest["members"]
    counts = manifest["counts"]
    for name in ("verts", "faces"):
        path = os.path.join(root, manifest["templates"][name])
        check(md5_of(path) == manifest["templates"][f"{name}_md5"], f"{path}: md5 differs from dataset.json")
    VERTS = manifest["templates"]["vertices_per_hand"]
    template = np.load(os.path.join(root, manifest["templates"]["verts"]))
    faces = np.load(os.path.join(root, manifest["templates"]["faces"]))
    check(template.dtype == np.float32 and template.shape == (HANDS, VERTS, 3), f"template verts {template.dtype} {template.shape}")
    check(faces.dtype == np.int32 and faces.ndim == 3 and faces.shape[0] == HANDS and faces.shape[2] == 3, f"faces {faces.shape}")
    check(faces.min() >= 0 and faces.max() < VERTS, "template faces index out of range")

    shards = load_index(os.path.join(root, "shardindex.json"))
    check(len(shards) == counts["sequences"], f"index lists {len(shards)} shards, dataset.json counts {counts['sequences']}")
    for entry in shards:
        check(os.path.getsize(entry["path"]) == entry["filesize"], f"{entry['path']}: size differs from the index")
        check(md5_of(entry["path"]) == entry["md5sum"], f"{entry['path']}: md5 differs from the index")

    rgb_members = {m.split(".")[0]: m for m in members if m.startswith("cam") and m.count(".") == 1}
    cameras = sorted(int(c[3:]) for c in rgb_members)
    seen = 0
    for entry in shards:
        sequence = int(os.path.basename(entry["path"])[4:10])
        dataset = wds.WebDataset([entry["path"]], shardshuffle=False, empty_check=True).decode(wds.handle_extension("png jpg", pil_unconverted))
        frames = 0
        for frame, sample in enumerate(dataset):
            key = sample["__key__"]
            where = f"{entry['path']}, sample {key}"
            check(key == f"s{sequence:06d}f{frame:04d}", f"{where}: expected key s{sequence:06d}f{frame:04d}")
            present = sorted(k for k in sample if not k.startswith("__"))
            check(present == members, f"{where}: members {present}, dataset.json says {members}")
            check_points(sample, "verts.npy", VERTS, where)
            check_points(sample, "joints.npy", JOINTS, where)
            labels = sample["json"]
            check(isinstance(labels, dict), f"{where}: json is a {type(labels).__name__}, expected an object")
            for field, value in (("sequence", sequence), ("frame", frame)):
                check(labels.get(field, value) == value, f"{where}: json {field} is {labels.get(field)}, key says {value}")
            for camera in cameras:
                check_camera(sample, camera, rgb_members[f"cam{camera}"], where)
            for camera, cam in enumerate(labels.get("cameras", [])):
                check_projection(sample["joints.npy"], cam, f"{where}, camera {camera}")
            frames += 1
        check(frames == entry["nsamples"], f"{entry['path']}: {frames} samples, index says {entry['nsamples']}")
        seen += frames
    check(seen == counts["frames"], f"{seen} samples in all, dataset.json counts {counts['frames']}")

    split_dir = os.path.join(root, "splits")
    by_path = {e["path"]: e for e in shards}
    splits = sorted(os.listdir(split_dir)) if os.path.isdir(split_dir) else []
    for name in splits:
        for entry in load_index(os.path.join(split_dir, name)):
            check(entry["path"] in by_path, f"splits/{name}: {entry['url']} resolves to {entry['path']}, not an indexed shard")
            check(entry["md5sum"] == by_path[entry["path"]]["md5sum"], f"splits/{name}: {entry['url']} md5 differs from the index")

    if args.wids:
        import wids

        ds = wids.ShardListDataset(os.path.join(root, "shardindex.json"))
        check(len(ds) == counts["frames"], f"wids sees {len(ds)} samples")
        check(ds[0]["__key__"] == "s000000f0000", f"wids sample 0 is {ds[0]['__key__']}")

    print(f"read_webdataset.py: OK: {seen} samples in {len(shards)} shards, {len(cameras)} cameras, {len(splits)} splits checked")


if __name__ == "__main__":
    main()
