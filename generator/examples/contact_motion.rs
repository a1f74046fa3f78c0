//! How smoothly the hands move through their contacts: per-frame vertex speed of a sequence's
//! labels against the same motion without any collision handling, and how often and how far
//! the hands were pushed apart. The figures of issue 17.
//!
//! ```text
//! cargo run -p synthgen --example contact_motion -- [--seed 2] [--sequence 0] [--frames 1000]
//! ```
//!
//! A frame's speed is the largest distance any vertex of either hand moved since the previous
//! frame (mm); percentiles are over the frames of the sequence.

use anyhow::{Context, Result};
use nalgebra::Vector3;
use synthgen::assets::{HandAsset, HandSide};
use synthgen::labels::{LabelConfig, LabelGenerator};
use synthgen::motion::keyframes::KeyPoseLibrary;
use synthgen::motion::{MotionContext, SequencePlan};
use synthgen::poses::default_key_poses;

/// The largest distance (m) a vertex of either hand moved between two frames.
fn largest_move(a: &[Vec<[f32; 3]>; 2], b: &[Vec<[f32; 3]>; 2]) -> f64 {
    let distance = |p: &[f32; 3], q: &[f32; 3]| (0..3).map(|i| f64::from(p[i] - q[i]).powi(2)).sum::<f64>().sqrt();
    (0..2).flat_map(|h| a[h].iter().zip(&b[h]).map(|(p, q)| distance(p, q))).fold(0.0, f64::max)
}

fn report(what: &str, frames: &[[Vec<[f32; 3]>; 2]]) {
    let mut speeds: Vec<f64> = frames.windows(2).map(|w| 1000.0 * largest_move(&w[0], &w[1])).collect();
    speeds.sort_by(f64::total_cmp);
    let q = |p: f64| speeds[((speeds.len() - 1) as f64 * p).round() as usize];
    println!(
        "{what}: per-frame vertex speed p50 {:.1} mm, p90 {:.1}, p99 {:.1}, max {:.1}; {} frames above 80 mm",
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0),
        speeds.iter().filter(|&&s| s > 80.0).count()
    );
}

fn main() -> Result<()> {
    let (mut seed, mut sequence, mut frames) = (2u64, 0u32, 1000u32);
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().with_context(|| format!("{arg} needs a value"));
        match arg.as_str() {
            "--seed" => seed = value()?.parse()?,
            "--sequence" => sequence = value()?.parse()?,
            "--frames" => frames = value()?.parse()?,
            other => anyhow::bail!("unknown argument {other}; expected --seed, --sequence, --frames"),
        }
    }
    let rig = synthgen::rig::preset(synthgen::rig::DEFAULT_PRESET)?;
    let assets = [HandAsset::default_hand(HandSide::Left)?, HandAsset::default_hand(HandSide::Right)?];
    let library = KeyPoseLibrary::new(&default_key_poses())?;
    let mut config = LabelConfig::default();
    config.motion.sequence_length = frames;
    let generator = LabelGenerator::new(seed, &config, &rig, [&assets[0], &assets[1]], &library)?;

    let (mut labelled, mut pushes) = (Vec::new(), Vec::new());
    for frame in generator.sequence_frames(sequence) {
        let frame = frame?;
        pushes.push(frame.labels.collision_push_m);
        labelled.push(frame.vertices);
    }
    let context = MotionContext::new(&config.motion, &library, [&assets[0], &assets[1]])?;
    let plan = SequencePlan::new(seed, sequence);
    let free: Vec<[Vec<[f32; 3]>; 2]> = (0..frames)
        .map(|k| {
            let states = plan.hands_at(&context, k, &Vector3::zeros());
            std::array::from_fn(|h| assets[h].pose(&states[h].pose, &states[h].shape.to_shape(&assets[h])).vertices)
        })
        .collect();

    let pushed = pushes.iter().filter(|&&p| p > 0.0).count();
    let largest = pushes.iter().copied().fold(0.0, f64::max);
    let change = pushes.windows(2).map(|w| (w[1] - w[0]).abs()).fold(0.0, f64::max);
    println!("seed {seed}, sequence {sequence}, {frames} frames: {pushed} frames pushed apart, largest push {:.1} cm, largest change of the push between frames {:.1} mm", 100.0 * largest, 1000.0 * change);
    report("without collision handling", &free);
    report("labels", &labelled);
    Ok(())
}
