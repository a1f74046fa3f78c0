//! Refinement on the real hand: a finger bent past its joint limits until its
//! tip is sunk into the palm, as a network's prediction can be, two hands
//! pushed into each other by a known offset, and two copies of one hand a
//! centimetre apart.

use handmesh::metrics::{edge_strains, CollisionMetrics};
use handmesh::volume::intersection_volume;
use handmesh::{refine, RefineConfig, Solid, TriMesh};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use synthgen::assets::skinning::{Pose, Shape};
use synthgen::assets::{HandAsset, HandSide, BONE_NAMES};
use synthgen::poses::KeyPose;

/// The right hand, flat except for one finger whose three joints are flexed
/// by `flexion` degrees.
fn bent_finger(hand: &HandAsset, finger: &str, flexion: [f64; 3]) -> TriMesh {
    let mut pose = KeyPose::flat("bent");
    for (k, angle) in flexion.into_iter().enumerate() {
        let bone = BONE_NAMES.iter().position(|&b| b == format!("{finger}-{}", k + 1)).expect("finger bone");
        pose.joints[bone].flexion = angle;
    }
    posed(hand, &pose.pose(hand))
}

/// `hand`'s mesh in `pose` (root included), at the template's shape.
fn posed(hand: &HandAsset, pose: &Pose) -> TriMesh {
    TriMesh::new(hand.pose(pose, &Shape::default()).vertices, hand.mesh.triangles.clone())
}

/// Mean and largest relative change of edge length between two poses of one mesh.
fn edge_change(before: &TriMesh, after: &TriMesh) -> (f64, f64) {
    let strains = edge_strains(before, after);
    (strains.iter().sum::<f64>() / strains.len() as f64, strains.iter().copied().fold(0.0, f64::max))
}

#[test]
fn refinement_pulls_an_index_fingertip_out_of_the_palm() {
    let hand = HandAsset::default_hand(HandSide::Right).unwrap();
    // 220° over the three joints: the fingertip ends about a centimetre deep
    // in the palm (the MakeHuman finger needs over 200° to reach it).
    let input = bent_finger(&hand, "finger2", [80.0, 80.0, 60.0]);
    let mut meshes = [input.clone()];
    let report = refine(&mut meshes, &RefineConfig { voxel_sizes: vec![0.001], ..RefineConfig::default() }).unwrap();

    let (before, after) = (report.before.max_depth_mm(), report.after.max_depth_mm());
    assert!(before > 8.0, "the fingertip is sunk into the palm: max depth {before} mm");
    assert!(after <= 0.05 * before, "max depth {before} → {after} mm");
    let volume = |m: &CollisionMetrics| m.meshes[0].volumes[0].volume_cm3;
    assert!(volume(&report.before) > 0.5, "{}", report.before);
    assert!(volume(&report.after) <= 0.05 * volume(&report.before), "{}", report.after);
    // The report describes the meshes handed back.
    assert_eq!(CollisionMetrics::measure(&meshes, &[0.001]).unwrap(), report.after);

    let (mean, max) = edge_change(&input, &meshes[0]);
    assert!(mean < 0.02, "mean edge change {mean}, largest {max}");
}

#[test]
fn refinement_separates_two_flat_hands_mirrored_into_each_other_by_a_known_offset() {
    let (right, left) = (HandAsset::default_hand(HandSide::Right).unwrap(), HandAsset::default_hand(HandSide::Left).unwrap());
    let flat = KeyPose::flat("flat");
    let r = right.pose(&flat.pose(&right), &Shape::default());
    // The palm's normal from the wrist and the index and little knuckles, signed
    // towards where a flexed finger goes, made perpendicular to the forearm: along
    // the palm normal itself the forearm's cut rim (a sharp edge) sticks out
    // furthest, here the thumb's pad does.
    let point = |k: [f32; 3]| Vector3::new(f64::from(k[0]), f64::from(k[1]), f64::from(k[2]));
    let [wrist, index, little] = [0, 5, 17].map(|k| point(r.keypoints[k]));
    let mut n = (index - wrist).cross(&(little - wrist)).normalize();
    let mut bent = flat.clone();
    bent.joints[BONE_NAMES.iter().position(|&b| b == "finger3-1").unwrap()].flexion = 60.0;
    if n.dot(&(point(right.pose(&bent.pose(&right), &Shape::default()).keypoints[12]) - point(r.keypoints[12]))) < 0.0 {
        n = -n;
    }
    let axis = (wrist - r.bones[0].translation.vector).normalize();
    n = (n - n.dot(&axis) * axis).normalize();
    // The left hand is the right one mirrored in x (its flat pose included), so
    // reflecting it back in x and then in the plane n·x = d puts the mirror image
    // of the right hand on the far side of that plane, as a rigid motion. With d
    // `offset`/2 below the right hand's extreme h along n, the two hands overlap
    // by `offset` along n: the left one reaches down to h − offset.
    let input_right = TriMesh::new(r.vertices, right.mesh.triangles.clone());
    let extent = |m: &TriMesh, s: f64| m.positions.iter().map(|&p| s * n.dot(&point(p))).fold(f64::MIN, f64::max);
    let h = extent(&input_right, 1.0);
    let offset = 0.006;
    let d = h - offset / 2.0;
    let reflect = Matrix3::identity() - 2.0 * n * n.transpose();
    let rotation = Rotation3::from_matrix_unchecked(reflect * Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0)));
    let mut pose = flat.pose(&left);
    pose.root = Isometry3::from_parts(Translation3::from(2.0 * d * n), UnitQuaternion::from_rotation_matrix(&rotation));
    let input = [posed(&left, &pose), input_right];
    assert!((-extent(&input[0], -1.0) - (h - offset)).abs() < 1e-5, "the left hand reaches down to h − offset");

    let mut meshes = input.clone();
    let report = refine(&mut meshes, &RefineConfig { voxel_sizes: vec![0.001], ..RefineConfig::default() }).unwrap();
    // No vertex can be deeper than the overlap (the plane at the other hand's
    // extreme is outside it); at a rounded extreme, as for two spheres, the
    // extreme itself is nearly `offset` deep.
    let before = report.before.max_depth_mm();
    eprintln!("before: {}\nafter ({} iterations): {}", report.before, report.iterations, report.after);
    assert!(before <= 1e3 * offset + 0.01 && before >= 0.5e3 * offset, "max depth {before} mm for a {offset} m overlap");
    let volume = |m: &CollisionMetrics| m.pairs[0].volumes[0].volume_cm3;
    assert!(volume(&report.before) > 0.0, "{}", report.before);
    assert!(report.after.max_depth_mm() <= 0.05 * before, "max depth {before} → {} mm", report.after.max_depth_mm());
    assert!(volume(&report.after) <= 0.05 * volume(&report.before), "{}", report.after);
    for (a, b) in input.iter().zip(&meshes) {
        let (mean, max) = edge_change(a, b);
        assert!(mean < 0.02, "mean edge change {mean}, largest {max}");
    }
}

/// Two predictions of one hand a centimetre apart share most of their volume. Pushing
/// vertices out of that mangled both (12 % mean edge change, vertices moved 75 mm, still
/// penetrating); moved apart rigidly first, the local refinement only mends a thin rim.
#[test]
fn two_copies_of_a_hand_1_cm_apart_are_moved_apart_rigidly_not_mangled() {
    let input = two_copies_1_cm_apart();
    let config = RefineConfig { voxel_sizes: vec![0.002], ..RefineConfig::default() };
    let mut meshes = input.clone();
    let report = refine(&mut meshes, &config).unwrap();
    eprintln!("before: {}after ({} iterations): {}{:?}\n{:?}", report.before, report.iterations, report.after, report.separations, report.distortion);

    let volume = |m: &CollisionMetrics| m.pairs[0].volumes[0].volume_cm3;
    assert!(volume(&report.before) > 400.0, "{}", report.before);
    assert!(volume(&report.after) <= 0.01 * volume(&report.before), "{}", report.after);
    assert!(report.converged && !report.bounded, "{}", report.after);
    let [t0, t1] = [0, 1].map(|m| Vector3::from(report.translations[m]));
    assert_eq!(t0, -t1, "each moves half the way");
    // The shortest translation: four fifths of it leave far more than the residual shared.
    let (solid, moved) = (Solid::new(&input[0]).unwrap(), Solid::new(&translated(&input[1], 0.8 * (t1 - t0))).unwrap());
    let residual = config.separation.residual_fraction * report.separations[0].shared_cm3;
    assert!(intersection_volume(&solid, &moved, 0.002) * 1e6 > 2.0 * residual);

    for (m, (a, b)) in input.iter().zip(&meshes).enumerate() {
        assert_eq!(a.triangles, b.triangles);
        let (mean, max) = edge_change(a, b);
        assert!(mean <= config.max_mean_edge_change, "mesh {m}: mean edge change {mean}, largest {max}");
        let t = Vector3::from(report.translations[m]);
        let local = a.positions.iter().zip(&b.positions).map(|(p, q)| (point(*q) - point(*p) - t).norm()).fold(0.0, f64::max);
        assert!(local <= config.max_displacement, "mesh {m}: a vertex moved {local} m beyond the rigid {t:?}");
    }
}

/// The flat right hand and a copy of it 1 cm further along x.
fn two_copies_1_cm_apart() -> [TriMesh; 2] {
    let right = HandAsset::default_hand(HandSide::Right).unwrap();
    let hand = posed(&right, &KeyPose::flat("flat").pose(&right));
    [hand.clone(), translated(&hand, Vector3::new(0.01, 0.0, 0.0))]
}

fn translated(m: &TriMesh, t: Vector3<f64>) -> TriMesh {
    TriMesh::new(m.positions.iter().map(|p| std::array::from_fn(|k| (f64::from(p[k]) + t[k]) as f32)).collect(), m.triangles.clone())
}

fn point(p: [f32; 3]) -> Vector3<f64> {
    Vector3::from(p.map(f64::from))
}

/// The figures of the case above with neither the rigid step nor the distortion bound (as
/// refinement was before them), with the bound alone, and with both (the defaults), 50 s:
/// `cargo test -p synthgen --test it figures_of_two_copies -- --ignored --nocapture`.
#[test]
#[ignore = "prints figures, slow"]
fn figures_of_two_copies_1_cm_apart_with_and_without_the_rigid_step_and_the_bound() {
    let input = two_copies_1_cm_apart();
    let bound_only = RefineConfig {
        separation: handmesh::separate::SeparationConfig { gross_overlap_cm3: f64::INFINITY, ..Default::default() },
        ..RefineConfig::default()
    };
    let neither = RefineConfig { max_mean_edge_change: f64::INFINITY, max_displacement: f64::INFINITY, ..bound_only.clone() };
    for (name, config) in [("neither", neither), ("the bound alone", bound_only), ("both", RefineConfig::default())] {
        let config = RefineConfig { voxel_sizes: vec![0.001], ..config };
        let mut meshes = input.clone();
        let start = std::time::Instant::now();
        let report = refine(&mut meshes, &config).unwrap();
        let seconds = start.elapsed().as_secs_f64();
        let shared = |m: &CollisionMetrics| m.pairs[0].volumes[0].volume_cm3;
        eprintln!(
            "{name}: {seconds:.1} s, {} iterations, converged {}, bounded {}; shared {:.1} → {:.3} cm³ (0.1 cm voxels), \
             {} → {} penetrating vertices, max depth {:.2} → {:.2} mm",
            report.iterations,
            report.converged,
            report.bounded,
            shared(&report.before),
            shared(&report.after),
            report.before.penetrating_vertices(),
            report.after.penetrating_vertices(),
            report.before.max_depth_mm(),
            report.after.max_depth_mm()
        );
        for (m, (a, b)) in input.iter().zip(&meshes).enumerate() {
            let t = Vector3::from(report.translations[m]);
            let moved = |(p, q): (&[f32; 3], &[f32; 3])| (point(*q) - point(*p)).norm();
            let total = a.positions.iter().zip(&b.positions).map(moved).fold(0.0, f64::max);
            let (mean, max) = edge_change(a, b);
            eprintln!(
                "  mesh {m}: rigid {:.1} mm, mean edge change {:.2} % (largest {:.0} %), vertices moved up to {:.1} mm ({:.1} mm beyond the rigid move)",
                1e3 * t.norm(),
                100.0 * mean,
                100.0 * max,
                1e3 * total,
                report.distortion[m].max_displacement_mm
            );
        }
    }
}
