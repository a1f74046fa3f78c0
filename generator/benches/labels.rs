//! Label generation throughput on one core: frames per second of
//! `LabelGenerator::sequence_frames` (motion, skinning, hand–hand collision,
//! visibility ray casts for every camera), for the default assets and key poses.
//!
//! ```text
//! cargo bench -p synthgen --bench labels -- [--frames 1000] [--rig stereo-headset] [--sequences 2]
//! ```

use std::time::Instant;

use anyhow::{Context, Result};
use synthgen::assets::{HandAsset, HandSide};
use synthgen::labels::{LabelConfig, LabelGenerator};
use synthgen::motion::keyframes::KeyPoseLibrary;
use synthgen::poses::default_key_poses;

fn main() -> Result<()> {
    let mut frames = 1000u32;
    let mut sequences = 2u32;
    let mut rig_name = "stereo-headset".to_string();
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--frames" => frames = args.next().context("--frames N")?.parse()?,
            "--sequences" => sequences = args.next().context("--sequences N")?.parse()?,
            "--rig" => rig_name = args.next().context("--rig NAME|FILE")?,
            "--bench" => {}
            other => anyhow::bail!("unknown argument {other}; expected --frames, --sequences, --rig"),
        }
    }
    let rig = synthgen::rig::resolve(&rig_name)?;
    let assets = [HandAsset::default_hand(HandSide::Left)?, HandAsset::default_hand(HandSide::Right)?];
    let library = KeyPoseLibrary::new(&default_key_poses())?;
    let mut config = LabelConfig::default();
    config.motion.sequence_length = frames;
    let generator = LabelGenerator::new(0, &config, &rig, [&assets[0], &assets[1]], &library)?;
    let (mut total, mut pushed, mut seconds) = (0u64, 0u64, 0f64);
    for sequence in 0..sequences {
        let start = Instant::now();
        for frame in generator.sequence_frames(sequence) {
            pushed += u64::from(frame?.labels.collision_push_m > 0.0);
            total += 1;
        }
        seconds += start.elapsed().as_secs_f64();
    }
    println!(
        "rig {rig_name} ({} cameras): {total} frames in {seconds:.2} s = {:.0} frames/s on one thread; {:.1}% of frames had the hands pushed apart",
        rig.cameras().len(),
        total as f64 / seconds,
        100.0 * pushed as f64 / total as f64
    );
    Ok(())
}
