//! Deterministic synthetic samples and datasets for the tests, the `write_tiny_dataset`
//! example (which feeds the Python reader check) and the throughput benchmark.
//!
//! Every value is a function of the sample key, so two calls give identical samples and
//! a test can recompute what it wrote.
#![allow(dead_code)] // Each includer (test, example, bench) uses a different part.

use std::path::Path;

use dataset_spec::{
    Counts, DatasetManifest, DepthMap, GeneratorInfo, HandPoints, Member, RgbFormat, Sample, SampleKey, ShardIndex, ShardInfo, ShardWriter,
    Templates, DEFAULT_VERTS_PER_HAND, JOINTS_PER_HAND,
};
use image::{GrayImage, Luma, Rgb, RgbImage};

/// Image size and encoding of synthetic samples.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    pub cameras: u8,
    pub format: RgbFormat,
    pub width: u32,
    pub height: u32,
}

pub const TINY: Layout = Layout { cameras: 2, format: RgbFormat::Png, width: 16, height: 12 };

impl Layout {
    pub fn members(&self) -> Vec<Member> {
        Member::full_set(self.cameras, self.format)
    }
}

/// A small xorshift generator: image noise that PNG cannot squeeze away, so synthetic
/// images have realistic encoded sizes. Seeded from the key, never from the clock.
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

pub fn points(key: SampleKey, per_hand: usize) -> HandPoints {
    let t = key.frame() as f32 * 0.01 + key.sequence() as f32;
    let hand = |h: usize| {
        (0..per_hand)
            .map(|i| {
                let a = i as f32 * 0.37 + t;
                [0.05 * a.cos() + if h == 0 { -0.1 } else { 0.1 }, 0.05 * a.sin(), 0.4 + 0.001 * i as f32]
            })
            .collect()
    };
    [hand(0), hand(1)]
}

pub fn labels(key: SampleKey) -> serde_json::Value {
    serde_json::json!({
        "sequence": key.sequence(),
        "frame": key.frame(),
        "pose_ids": [key.frame() % 7, (key.frame() + 3) % 7],
    })
}

/// A full sample: per camera RGB (gradient plus `noise` bits of noise per channel), depth
/// (0 on the left tenth, a ramp elsewhere) and mask (left third 1, right third 2).
pub fn sample_with_noise(key: SampleKey, layout: Layout, noise_bits: u32) -> Sample {
    let mut sample = Sample::new(key);
    let Layout { width, height, .. } = layout;
    for camera in 0..layout.cameras {
        let mut rng = XorShift(0x9E37_79B9_7F4A_7C15 ^ (u64::from(key.sequence()) << 32 | u64::from(key.frame()) << 8 | u64::from(camera)));
        let mask_noise = (1u64 << noise_bits) - 1;
        let rgb = RgbImage::from_fn(width, height, |x, y| {
            let n = (rng.next() & mask_noise) as u8;
            Rgb([(x * 255 / width) as u8 ^ n, (y * 255 / height) as u8 ^ n, (key.frame() as u8).wrapping_add(camera)])
        });
        sample.set_rgb(camera, layout.format, &rgb).unwrap();
        let metres = (0..width * height).map(|i| if i % width < width / 10 { 0.0 } else { 0.3 + 0.0001 * i as f32 + 0.01 * camera as f32 }).collect();
        sample.set_depth(camera, &DepthMap { width, height, metres }).unwrap();
        let mask = GrayImage::from_fn(width, height, |x, _| Luma([(3 * x / width) as u8 % 3]));
        sample.set_mask(camera, &mask).unwrap();
    }
    sample.set_verts(&points(key, DEFAULT_VERTS_PER_HAND)).unwrap();
    sample.set_joints(&points(key, JOINTS_PER_HAND)).unwrap();
    sample.set_labels(&labels(key)).unwrap();
    sample
}

pub fn sample(key: SampleKey, layout: Layout) -> Sample {
    sample_with_noise(key, layout, 2)
}

pub fn key(sequence: u32, frame: u32) -> SampleKey {
    SampleKey::new(sequence, frame).unwrap()
}

/// Writes the shard of `sequence` with `frames` synthetic samples.
pub fn write_shard(root: &Path, sequence: u32, frames: u32, layout: Layout) -> ShardInfo {
    let mut writer = ShardWriter::create(root, sequence, &layout.members()).unwrap();
    for frame in 0..frames {
        writer.write_sample(&sample(key(sequence, frame), layout)).unwrap();
    }
    writer.finish().unwrap()
}

pub fn templates() -> Templates {
    let key = key(0, 0);
    let tris = |flip: bool| (0..DEFAULT_VERTS_PER_HAND as u32 - 2).map(|i| if flip { [i, i + 2, i + 1] } else { [i, i + 1, i + 2] }).collect();
    Templates { verts: points(key, DEFAULT_VERTS_PER_HAND), faces: [tris(true), tris(false)] }
}

/// Writes a complete dataset: templates, manifest, every shard, `shardindex.json`.
pub fn write_dataset(root: &Path, counts: Counts, layout: Layout) -> (DatasetManifest, ShardIndex) {
    let manifest = DatasetManifest {
        spec_version: dataset_spec::SPEC_VERSION,
        generator: GeneratorInfo { name: "dataset_spec-tests".to_owned(), version: env!("CARGO_PKG_VERSION").to_owned(), git_revision: None },
        seed: 7,
        config: serde_json::json!({"frames": counts.frames, "note": "synthetic samples of dataset_spec/tests/common"}),
        rig: serde_json::json!({"cameras": layout.cameras, "width": layout.width, "height": layout.height}),
        renderer: None,
        members: layout.members(),
        templates: templates().write(root).unwrap(),
        counts,
    };
    manifest.write(root).unwrap();
    let entries = (0..counts.sequences).map(|s| write_shard(root, s, counts.frames_in_sequence(s).unwrap(), layout).index_entry()).collect();
    let index = ShardIndex::new("synthgen", entries);
    index.write(&root.join(dataset_spec::INDEX_FILE)).unwrap();
    (manifest, index)
}
