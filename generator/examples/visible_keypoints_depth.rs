//! Checks a rendered dataset's keypoint visibility against its own depth maps: of the keypoints
//! labelled visible whose pixel shows a surface, how many have more than 20 mm or 30 mm of
//! their own hand in front of them (the joint's depth minus the rendered depth at its pixel,
//! where the mask there is its own hand). These are the figures of issue 17.
//!
//! ```text
//! cargo run --release -p synthgen --example visible_keypoints_depth -- DATASET
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result};
use dataset_spec::{DatasetManifest, FrameLabels, ShardReader};
use synthgen::assets::is_fingertip;

/// Counts of one kind of keypoint (joints or fingertips).
#[derive(Default)]
struct Tally {
    /// Labelled visible, with a surface at their pixel.
    on_surface: usize,
    /// Of those, by how much (m) their own hand lies in front of them, where it is their own hand.
    own_in_front: Vec<f64>,
}

impl Tally {
    fn report(&self, what: &str) {
        let over = |mm: f64| self.own_in_front.iter().filter(|&&d| d > mm / 1000.0).count();
        let share = |n: usize| 100.0 * n as f64 / self.on_surface.max(1) as f64;
        let largest = self.own_in_front.iter().copied().fold(0.0, f64::max);
        println!(
            "{what}: {} labelled visible on a surface; {} ({:.1} %) with more than 30 mm of their own hand in front, {} ({:.1} %) more than 20 mm; largest {:.1} mm",
            self.on_surface,
            over(30.0),
            share(over(30.0)),
            over(20.0),
            share(over(20.0)),
            1000.0 * largest
        );
    }
}

fn main() -> Result<()> {
    let dir = PathBuf::from(std::env::args().nth(1).context("usage: visible_keypoints_depth DATASET")?);
    let manifest = DatasetManifest::read(&dir)?;
    let mut tallies = [Tally::default(), Tally::default()];
    for sequence in 0..manifest.counts.sequences {
        let path = dataset_spec::shard_path(&dir, sequence);
        for sample in ShardReader::open(&path).with_context(|| format!("opening {}", path.display()))? {
            let sample = sample?;
            let labels: FrameLabels = sample.labels()?;
            let joints = sample.joints()?;
            for (c, cam) in labels.cameras.iter().enumerate() {
                let c = u8::try_from(c)?;
                let (mask, depth) = (sample.mask(c)?, sample.depth(c)?);
                let t = cam.t_cam_world;
                for h in 0..2 {
                    for k in (0..21).filter(|&k| cam.keypoints_visible[h][k]) {
                        let [u, v] = cam.keypoints_2d[h][k].context("a visible keypoint without a pixel")?.map(|x| x.floor() as u32);
                        let (u, v) = (u.min(cam.width - 1), v.min(cam.height - 1));
                        let seen = depth.metres[(v * cam.width + u) as usize];
                        if seen == 0.0 {
                            continue;
                        }
                        let tally = &mut tallies[usize::from(is_fingertip(k))];
                        tally.on_surface += 1;
                        if usize::from(mask.get_pixel(u, v).0[0]) == h + 1 {
                            let p = joints[h][k].map(f64::from);
                            let z = t[2][0] * p[0] + t[2][1] * p[1] + t[2][2] * p[2] + t[2][3];
                            tally.own_in_front.push(z - f64::from(seen));
                        }
                    }
                }
            }
        }
    }
    tallies[0].report("joints (keypoints inside the hand)");
    tallies[1].report("fingertips (surface vertices)");
    Ok(())
}
