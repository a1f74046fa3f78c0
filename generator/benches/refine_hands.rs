//! Mesh refinement on posed hands, the figures of the paper's supplementary table
//! (maximum penetration 5.3 → 0.16 mm, intersection volume 2.0 → 0.09 cm³):
//!
//! ```text
//! cargo bench -p synthgen --no-default-features --bench refine_hands -- [--meshes 200] [--pairs 50] [--seed 0]
//!     [--iterations 100] [--collision-weight 3] [--push-fraction 0.5]
//!     [--extra-flexion 20] [--overflex 1.2,1.6]
//! ```
//!
//! Self-penetration: the right hand in a key pose drawn at random, with every finger and
//! thumb joint flexed `--extra-flexion` degrees further and then by a factor drawn from
//! `--overflex`, mostly past its limit, so that fingertips cut into the palm and into each
//! other. The defaults give packed fists (about 9 mm deep), deeper than the paper's network
//! predictions; `--extra-flexion 10 --overflex 1.0,1.4` starts near the paper's 5 mm and
//! `--extra-flexion 0 --overflex 1.0,1.3` gives mild contacts (about 1 mm). Hand–hand: the right hand in one
//! key pose and the mirrored left hand in another, pushed into each other by 0.5–2 cm.
//! Only meshes that penetrate before refinement are counted. Refinement is timed alone
//! (no volumes in its report); metrics use 0.5 cm voxels (the paper's) and 0.1 cm.

use std::time::Instant;

use anyhow::{Context, Result};
use handmesh::metrics::{edge_strains, CollisionMetrics, DEFAULT_VOXEL_SIZES};
use handmesh::{refine, RefineConfig, TriMesh};
use nalgebra::Isometry3;
use rand::{Rng, SeedableRng};
use synthgen::assets::skinning::Shape;
use synthgen::assets::{HandAsset, HandSide, BONE_NAMES};
use synthgen::poses::{default_key_poses, KeyPose};

struct Totals {
    name: &'static str,
    count: usize,
    resolved: usize,
    /// Meshes whose maximum penetration fell by at least 95 %.
    reduced_95: usize,
    depth: [f64; 2],
    volume: [[f64; 2]; 2],
    seconds: f64,
    edge_change: f64,
    /// Largest relative change of any one edge, over all meshes.
    max_edge_change: f64,
    worst_after_mm: f64,
}

impl Totals {
    fn new(name: &'static str) -> Self {
        Totals {
            name,
            count: 0,
            resolved: 0,
            reduced_95: 0,
            depth: [0.0; 2],
            volume: [[0.0; 2]; 2],
            seconds: 0.0,
            edge_change: 0.0,
            max_edge_change: 0.0,
            worst_after_mm: 0.0,
        }
    }

    fn add(&mut self, meshes: Vec<TriMesh>, config: &RefineConfig) -> Result<()> {
        let before = CollisionMetrics::measure(&meshes, &DEFAULT_VOXEL_SIZES)?;
        if before.penetrating_vertices() == 0 {
            return Ok(());
        }
        let mut refined = meshes.clone();
        let start = Instant::now();
        let report = refine(&mut refined, config)?;
        self.seconds += start.elapsed().as_secs_f64();
        let after = CollisionMetrics::measure(&refined, &DEFAULT_VOXEL_SIZES)?;
        self.count += 1;
        self.resolved += usize::from(report.converged);
        self.reduced_95 += usize::from(after.max_depth_mm() <= 0.05 * before.max_depth_mm());
        for (i, m) in [&before, &after].into_iter().enumerate() {
            self.depth[i] += m.max_depth_mm();
            for v in 0..2 {
                self.volume[i][v] += volume(m, v);
            }
        }
        self.worst_after_mm = self.worst_after_mm.max(after.max_depth_mm());
        let (mean, max) = edge_change(&meshes, &refined);
        self.edge_change += mean;
        self.max_edge_change = self.max_edge_change.max(max);
        Ok(())
    }

    fn print(&self) {
        if self.count == 0 {
            println!("{}: no penetrating meshes", self.name);
            return;
        }
        let n = self.count as f64;
        println!(
            "{}: {} penetrating meshes, {} fully resolved, {} with ≥ 95 % of their depth removed; mean max penetration {:.2} → {:.3} mm (worst after {:.3}); \
             mean volume {:.3} → {:.4} cm³ at 0.5 cm voxels, {:.3} → {:.4} cm³ at 0.1 cm; \
             mean |edge length change| {:.2} % (largest {:.0} %); refine {:.2} s per mesh",
            self.name,
            self.count,
            self.resolved,
            self.reduced_95,
            self.depth[0] / n,
            self.depth[1] / n,
            self.worst_after_mm,
            self.volume[0][0] / n,
            self.volume[1][0] / n,
            self.volume[0][1] / n,
            self.volume[1][1] / n,
            100.0 * self.edge_change / n,
            100.0 * self.max_edge_change,
            self.seconds / n
        );
    }
}

/// Self and hand–hand intersection volume with voxel size `DEFAULT_VOXEL_SIZES[v]`.
fn volume(m: &CollisionMetrics, v: usize) -> f64 {
    m.meshes.iter().map(|s| s.volumes[v].volume_cm3).chain(m.pairs.iter().map(|p| p.volumes[v].volume_cm3)).sum()
}

/// Mean and largest relative change of edge length over all edges of all meshes.
fn edge_change(before: &[TriMesh], after: &[TriMesh]) -> (f64, f64) {
    let strains: Vec<f64> = before.iter().zip(after).flat_map(|(a, b)| edge_strains(a, b)).collect();
    (strains.iter().sum::<f64>() / strains.len().max(1) as f64, strains.iter().copied().fold(0.0, f64::max))
}

fn main() -> Result<()> {
    let (mut meshes, mut pairs, mut seed) = (200usize, 50usize, 0u64);
    let (mut extra_flexion, mut overflex) = (20.0f64, 1.2f64..1.6);
    // Refinement timed alone: no volumes in its own report.
    let mut config = RefineConfig { voxel_sizes: Vec::new(), ..RefineConfig::default() };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--meshes" => meshes = args.next().context("--meshes N")?.parse()?,
            "--pairs" => pairs = args.next().context("--pairs N")?.parse()?,
            "--seed" => seed = args.next().context("--seed S")?.parse()?,
            "--iterations" => config.max_iterations = args.next().context("--iterations N")?.parse()?,
            "--collision-weight" => config.collision_weight = args.next().context("--collision-weight W")?.parse()?,
            "--push-fraction" => config.push_fraction = args.next().context("--push-fraction F")?.parse()?,
            "--extra-flexion" => extra_flexion = args.next().context("--extra-flexion DEGREES")?.parse()?,
            "--overflex" => {
                let range = args.next().context("--overflex LO,HI")?;
                let (lo, hi) = range.split_once(',').with_context(|| format!("--overflex {range}: expected LO,HI"))?;
                overflex = lo.parse()?..hi.parse()?;
                anyhow::ensure!(overflex.start < overflex.end, "--overflex {range}: expected LO < HI");
            }
            "--bench" => {}
            other => anyhow::bail!(
                "unknown argument {other}; expected --meshes, --pairs, --seed, --iterations, --collision-weight, --push-fraction, --extra-flexion, --overflex"
            ),
        }
    }
    let right = HandAsset::default_hand(HandSide::Right)?;
    let left = HandAsset::default_hand(HandSide::Left)?;
    let poses = default_key_poses().poses;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mesh = |asset: &HandAsset, pose: &KeyPose, root: Isometry3<f64>| {
        let mut p = pose.pose(asset);
        p.root = root;
        TriMesh::new(asset.pose(&p, &Shape::default()).vertices, asset.mesh.triangles.clone())
    };

    let mut single = Totals::new("self-penetration");
    for _ in 0..meshes {
        let mut pose = poses[rng.random_range(0..poses.len())].clone();
        let factor = rng.random_range(overflex.clone());
        for (b, joint) in pose.joints.iter_mut().enumerate() {
            if BONE_NAMES[b].starts_with("finger") {
                joint.flexion = (joint.flexion.max(0.0) + extra_flexion) * factor;
            }
        }
        single.add(vec![mesh(&right, &pose, Isometry3::identity())], &config)?;
    }
    single.print();

    let mut mutual = Totals::new("hand–hand");
    for _ in 0..pairs {
        let (a, b) = (&poses[rng.random_range(0..poses.len())], &poses[rng.random_range(0..poses.len())]);
        let depth = rng.random_range(0.005..0.02);
        // The mirrored hand, palm to palm: place it so the two hands' bounding boxes overlap by `depth` in x.
        let r = mesh(&right, a, Isometry3::identity());
        let l0 = mesh(&left, b, Isometry3::identity());
        let max_x = |m: &TriMesh| m.positions.iter().map(|p| f64::from(p[0])).fold(f64::MIN, f64::max);
        let min_x = |m: &TriMesh| m.positions.iter().map(|p| f64::from(p[0])).fold(f64::MAX, f64::min);
        let shift = max_x(&r) - min_x(&l0) - depth;
        let l = mesh(&left, b, Isometry3::translation(shift, 0.0, 0.0));
        mutual.add(vec![l, r], &config)?;
    }
    mutual.print();
    Ok(())
}
