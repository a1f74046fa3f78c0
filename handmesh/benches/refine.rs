//! Time per refinement of ~4000-vertex meshes: `cargo bench -p handmesh --bench refine`.
//!
//! Two constructed cases (see `handmesh::shapes`): a self-overlapping coil
//! of 4032 vertices (168 rings of 24), and two spheres of 2562 vertices each pushed 1 cm into
//! each other. Refinement runs without volumes in the report (its own cost);
//! the metrics, with 0.5 and 0.1 cm voxels, are timed on their own.

use std::time::{Duration, Instant};

use handmesh::metrics::{CollisionMetrics, DEFAULT_VOXEL_SIZES};
use handmesh::shapes::{coil, icosphere};
use handmesh::{refine, RefineConfig, TriMesh};

const RUNS: usize = 5;

fn median(mut times: Vec<Duration>) -> Duration {
    times.sort();
    times[times.len() / 2]
}

fn bench(name: &str, meshes: &[TriMesh]) {
    let config = RefineConfig { voxel_sizes: Vec::new(), ..RefineConfig::default() };
    let vertices: usize = meshes.iter().map(|m| m.positions.len()).sum();
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..RUNS {
        let mut work = meshes.to_vec();
        let start = Instant::now();
        let report = refine(&mut work, &config).expect("refinement runs");
        times.push(start.elapsed());
        last = Some((report, work));
    }
    let (report, refined) = last.expect("RUNS > 0");
    println!(
        "{name}: {vertices} vertices, refine median {:.1} ms over {RUNS} runs, {} iterations, max depth {:.3} → {:.3} mm",
        median(times).as_secs_f64() * 1e3,
        report.iterations,
        report.before.max_depth_mm(),
        report.after.max_depth_mm(),
    );
    let start = Instant::now();
    let before = CollisionMetrics::measure(meshes, &DEFAULT_VOXEL_SIZES).expect("metrics run");
    println!("{name}: metrics with voxels {DEFAULT_VOXEL_SIZES:?} m took {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
    let after = CollisionMetrics::measure(&refined, &DEFAULT_VOXEL_SIZES).expect("metrics run");
    print!("before:\n{before}after:\n{after}");
}

fn main() {
    bench("coil", &[coil(0.04, 0.01, 0.012, 3.0 * std::f64::consts::PI, 168, 24)]);
    let d = 0.05;
    let dir = nalgebra::Vector3::new(1.0, (1.0 + 5f64.sqrt()) / 2.0, 0.0).normalize() * d;
    bench("two spheres", &[icosphere([0.0; 3], 0.03, 4), icosphere([dir.x, dir.y, dir.z], 0.03, 4)]);
}
