//! Time of linear blend skinning both hands (`cargo bench -p synthgen --bench skinning`).
//!
//! A plain timing loop rather than criterion: one number per run is all the
//! issue asks for, and it keeps the dependency tree small.

use std::hint::black_box;
use std::time::Instant;

use synthgen::assets::skinning::Shape;
use synthgen::assets::{HandAsset, HandSide};
use synthgen::poses::default_key_poses;

fn main() {
    let hands = HandSide::BOTH.map(|s| HandAsset::default_hand(s).expect("embedded hand"));
    let set = default_key_poses();
    let poses: Vec<_> = hands.iter().map(|h| set.poses.iter().map(|p| p.pose(h)).collect::<Vec<_>>()).collect();
    let shape = Shape { target_weights: vec![0.3; hands[0].shape_targets.len()] };
    let rounds = 2000;
    let start = Instant::now();
    for i in 0..rounds {
        for (h, p) in hands.iter().zip(&poses) {
            black_box(h.pose(&p[i % p.len()], &shape));
        }
    }
    let per_frame = start.elapsed().as_secs_f64() / rounds as f64;
    println!(
        "skinning both hands (2 × {} vertices, shape applied): {:.1} µs per frame, {:.0} frames/s on one core",
        hands[0].mesh.positions.len(),
        per_frame * 1e6,
        1.0 / per_frame
    );
}
