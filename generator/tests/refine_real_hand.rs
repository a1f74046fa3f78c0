//! Refinement on the real hand: a finger bent past its joint limits until its
//! tip is sunk into the palm, as a network's prediction can be.

use handmesh::metrics::{edge_strains, CollisionMetrics};
use handmesh::{refine, RefineConfig, TriMesh};
use synthgen::assets::skinning::Shape;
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
    TriMesh::new(hand.pose(&pose.pose(hand), &Shape::default()).vertices, hand.mesh.triangles.clone())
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
