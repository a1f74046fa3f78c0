//! The dataset format works for the PyTorch users who consume it: a dataset rendered by
//! `synthgen render` (pixels and labels, two rigs' worth of camera models), indexed and
//! split by `synthgen`, is read back with the PyPI `webdataset` package by
//! `tests/python/read_webdataset.py`, which checks it against SPEC.md (members, dtypes,
//! shapes, image modes, depth channel, MD5s, and every keypoint's pixel against the joint
//! projected with the stored K and T_cam_world), and loaded with Hugging Face `datasets`
//! (`load_dataset(DIR)` through the dataset card, and `load_dataset("webdataset", ...)` with
//! the card's columns) by `tests/python/load_with_hf_datasets.py`.
//!
//! The scripts' virtual environment (webdataset, numpy, pillow, OpenEXR, datasets from
//! PyPI) is kept in `target/python-venv`.

use std::path::Path;
use std::process::Command;

fn synthgen(args: &[&str], dir: &Path) {
    let output = Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).arg(dir).output().unwrap();
    assert!(output.status.success(), "synthgen {args:?} failed:\n{}", String::from_utf8_lossy(&output.stderr));
}

#[test]
fn a_rendered_dataset_reads_with_the_python_webdataset_and_hugging_face_datasets_packages() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let dir = tempfile::tempdir().unwrap();
    // PNG for the pinhole rig, the worker's own JPEGs for the fisheye one.
    for (rig, scale, format) in [("stereo-headset", "0.1", "png"), ("quad-headset", "0.08", "jpeg")] {
        let out = dir.path().join(rig);
        let render = [
            "render",
            "--rig",
            rig,
            "--scale",
            scale,
            "--image-format",
            format,
            "--frames",
            "3",
            "--sequence-length",
            "2",
            "--samples",
            "1",
            "--no-denoise",
            // The first sequence under a sky and bare-armed, the second under a map in sleeves.
            "--seed",
            "4",
            "--out",
        ];
        synthgen(&render, &out);
        synthgen(&["index"], &out);
        synthgen(&["split", "--test", "0.5"], &out);
        let output = Command::new("bash")
            .arg(repo.join("tests/python/check_tiny_dataset.sh"))
            .arg(&out)
            .env("PY_VENV", repo.join("target/python-venv"))
            .output()
            .unwrap();
        let log = format!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
        assert!(output.status.success(), "{rig}: the Python reader rejected the dataset:\n{log}");
        assert!(log.contains("OK: 3 samples in 2 shards"), "{log}");
        assert!(log.contains("OK: 3 rows in splits test (1), train (2)") || log.contains("OK: 3 rows in splits test (2), train (1)"), "{log}");
        if rig == "stereo-headset" {
            // Without the card, `datasets` would take the first shard's nulls for the types.
            assert!(
                !log.contains("absent from the first: none"),
                "the first shard has every optional field the second has; pick a seed where it does not:\n{log}"
            );
        }
    }
}
