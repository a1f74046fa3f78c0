//! Tiny datasets for the dataset-stage tests, written through `dataset_spec`'s writer and
//! `synthgen::dataset::open_output`: a tube-shaped stand-in template with the format's
//! 4023 vertices per hand, and samples that pose it rigidly per frame, so every label
//! check has a true answer.

use std::path::{Path, PathBuf};

use dataset_spec::{
    FrameLabels, HandPoints, HandTriangles, Member, RgbFormat, Sample, SampleKey, ShardInfo, ShardWriter, Templates, DEFAULT_VERTS_PER_HAND,
};
use image::{GrayImage, RgbImage};
use synthgen::dataset::{open_output, DatasetDescription, DatasetPlan, OutputState};

/// Rings × segments of the tube: 149 × 27 = 4023 vertices.
const RINGS: u32 = 149;
const SEGMENTS: u32 = 27;
pub const WIDTH: u32 = 8;
pub const HEIGHT: u32 = 6;

/// A tube 0.3 m long along y, radius 0.03 m, centred at x = ∓0.1 for left/right.
pub fn templates() -> Templates {
    let hand = |offset: f32| -> Vec<[f32; 3]> {
        (0..RINGS)
            .flat_map(|r| {
                (0..SEGMENTS).map(move |s| {
                    let a = s as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
                    [offset + 0.03 * a.cos(), 0.3 * r as f32 / (RINGS - 1) as f32, 0.4 + 0.03 * a.sin()]
                })
            })
            .collect()
    };
    let faces: Vec<[u32; 3]> = (0..RINGS - 1)
        .flat_map(|r| {
            (0..SEGMENTS).flat_map(move |s| {
                let v = |r: u32, s: u32| r * SEGMENTS + s % SEGMENTS;
                [[v(r, s), v(r + 1, s), v(r, s + 1)], [v(r, s + 1), v(r + 1, s), v(r + 1, s + 1)]]
            })
        })
        .collect();
    let verts = [hand(-0.1), hand(0.1)];
    assert_eq!(verts[0].len(), DEFAULT_VERTS_PER_HAND);
    let faces: HandTriangles = [faces.clone(), faces];
    Templates { verts, faces }
}

/// The template rotated about its own axis by an angle that depends on the key.
pub fn posed_verts(key: SampleKey) -> HandPoints {
    let t = templates();
    let angle = key.frame() as f32 * 0.1 + key.sequence() as f32;
    let (sin, cos) = angle.sin_cos();
    let pose = |points: &[[f32; 3]], offset: f32| -> Vec<[f32; 3]> {
        points
            .iter()
            .map(|&[x, y, z]| {
                let (dx, dz) = (x - offset, z - 0.4);
                [offset + cos * dx - sin * dz, y, 0.4 + sin * dx + cos * dz]
            })
            .collect()
    };
    [pose(t.verts[0].as_slice(), -0.1), pose(t.verts[1].as_slice(), 0.1)]
}

/// 21 keypoints on each tube's axis.
pub fn joints() -> HandPoints {
    let hand = |offset: f32| (0..21).map(|j| [offset, 0.3 * j as f32 / 20.0, 0.4]).collect();
    [hand(-0.1), hand(0.1)]
}

pub fn members() -> Vec<Member> {
    Member::full_set(1, RgbFormat::Png)
}

/// A complete sample with members `members` (a subset of [`members`] makes a bad one).
pub fn sample(key: SampleKey, members: &[Member]) -> Sample {
    let mut sample = Sample::new(key);
    let shade = (key.frame() * 7 + key.sequence() * 13) as u8;
    let full = {
        let mut s = Sample::new(key);
        s.set_rgb(0, RgbFormat::Png, &RgbImage::from_fn(WIDTH, HEIGHT, |x, y| image::Rgb([x as u8 * 30, y as u8 * 40, shade]))).unwrap();
        s.set_mask(0, &GrayImage::from_fn(WIDTH, HEIGHT, |x, _| image::Luma([(x % 3) as u8]))).unwrap();
        let metres = (0..WIDTH * HEIGHT).map(|i| 0.3 + i as f32 * 0.01).collect();
        s.set_depth(0, &dataset_spec::DepthMap { width: WIDTH, height: HEIGHT, metres }).unwrap();
        s.set_verts(&posed_verts(key)).unwrap();
        s.set_joints(&joints()).unwrap();
        // A blank record but for the key's numbers, which `verify` checks against the key.
        s.set_labels(&FrameLabels { sequence: key.sequence(), frame: key.frame(), ..FrameLabels::default() }).unwrap();
        s
    };
    for member in members {
        sample.insert(*member, full.get(*member).unwrap().to_vec());
    }
    sample
}

pub fn description(plan: DatasetPlan, seed: u64) -> DatasetDescription {
    DatasetDescription {
        generator: DatasetDescription::this_generator(),
        seed,
        config: serde_json::json!({"scene": {"hdri_strength": 1.0, "skin": "default"}, "image": [WIDTH, HEIGHT]}),
        rig: serde_json::json!({"cameras": [{"name": "cam0", "width": WIDTH, "height": HEIGHT}]}),
        renderer: None,
        members: members(),
        plan,
        templates: templates(),
    }
}

/// Writes the shard of `sequence` with every sample having `members`.
pub fn write_shard(root: &Path, plan: &DatasetPlan, sequence: u32, members: &[Member]) -> ShardInfo {
    let mut writer = ShardWriter::create(root, sequence, members).unwrap();
    for frame in 0..plan.frames_in(sequence).unwrap() {
        writer.write_sample(&sample(SampleKey::new(sequence, frame).unwrap(), members)).unwrap();
    }
    writer.finish().unwrap()
}

/// A complete dataset of `frames` frames in sequences of `length`, without an index.
pub fn write_dataset(root: &Path, frames: u64, length: u32) -> DatasetPlan {
    let plan = DatasetPlan::new(frames, length).unwrap();
    assert_eq!(open_output(root, &description(plan, 7)).unwrap(), OutputState::Created);
    for sequence in 0..plan.sequences() {
        write_shard(root, &plan, sequence, &members());
    }
    plan
}

/// Runs the synthgen binary; returns (success, stdout, stderr).
pub fn synthgen(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

pub fn path_str(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// Every file under `root` (relative path → bytes), for "nothing changed" checks.
pub fn snapshot(root: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_owned()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.insert(path.strip_prefix(root).unwrap().to_owned(), std::fs::read(&path).unwrap());
            }
        }
    }
    files
}
