//! The key poses: limits, names, sign conventions, penetration and reproducibility.

use synthgen::assets::skinning::Shape;
use synthgen::assets::{HandAsset, HandSide};
use synthgen::poses::{self, generate, KeyPoseSet};

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>().sqrt()
}

#[test]
fn the_default_set_has_100_poses_within_limits_with_the_named_ones() {
    let set = poses::default_key_poses();
    assert_eq!(set.poses.len(), 100);
    for p in &set.poses {
        assert_eq!(p.limit_violation(), None, "{}", p.name);
    }
    for name in ["open", "relaxed", "fist", "point", "pinch", "ok", "thumbs_up", "peace", "claw", "cylinder_grasp", "sphere_grasp", "flat"] {
        set.get(name).unwrap_or_else(|e| panic!("{e}"));
    }
    let mut names: Vec<&str> = set.poses.iter().map(|p| p.name.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), 100, "pose names are unique");
}

#[test]
fn a_fist_curls_every_fingertip_toward_the_palm_on_both_hands() {
    let set = poses::default_key_poses();
    for side in HandSide::BOTH {
        let hand = HandAsset::default_hand(side).unwrap();
        let flat = hand.pose(&set.get("flat").unwrap().pose(&hand), &Shape::default());
        let fist = hand.pose(&set.get("fist").unwrap().pose(&hand), &Shape::default());
        for tip in [8, 12, 16, 20] {
            let (d_flat, d_fist) = (distance(flat.keypoints[tip], flat.keypoints[0]), distance(fist.keypoints[tip], fist.keypoints[0]));
            assert!(d_fist < d_flat * 0.9, "{side:?} tip {tip}: {d_fist} m from the wrist in a fist vs {d_flat} m flat");
        }
    }
}

#[test]
fn left_hand_poses_are_mirror_images_of_the_right() {
    let set = poses::default_key_poses();
    let (l, r) = (HandAsset::default_hand(HandSide::Left).unwrap(), HandAsset::default_hand(HandSide::Right).unwrap());
    for name in ["peace", "sample_50", "wave"] {
        let p = set.get(name).unwrap();
        let (pl, pr) = (l.pose(&p.pose(&l), &Shape::default()), r.pose(&p.pose(&r), &Shape::default()));
        for (a, b) in pl.vertices.iter().zip(&pr.vertices) {
            assert!(distance([-a[0], a[1], a[2]], *b) < 1e-5, "{name}");
        }
    }
}

#[test]
fn every_default_pose_is_free_of_self_penetration() {
    let hand = HandAsset::default_hand(HandSide::Right).unwrap();
    for p in &poses::default_key_poses().poses {
        assert!(generate::penetration_free(&hand, p).unwrap(), "{} penetrates itself", p.name);
    }
}

#[test]
fn a_pose_past_its_joint_limit_penetrates_and_is_rejected_from_files() {
    // Bending the index finger through the palm, far past its limits.
    let hand = HandAsset::default_hand(HandSide::Right).unwrap();
    let mut p = poses::default_key_poses().get("flat").unwrap().clone();
    for (bone, angle) in [(10, 100.0), (11, 150.0), (12, 150.0)] {
        p.joints[bone].flexion = angle;
    }
    assert!(p.limit_violation().is_some());
    assert!(!generate::penetration_free(&hand, &p).unwrap(), "a finger bent through the palm must penetrate");
    let set = KeyPoseSet { seed: 0, count: 1, generator: String::new(), poses: vec![p] };
    let err = KeyPoseSet::from_json(&set.to_json(), "bad.json").unwrap_err().to_string();
    assert!(err.contains("bad.json") && err.contains("finger2-1") && err.contains("outside its limits"), "{err}");
}

#[test]
fn regenerating_with_the_same_seed_gives_the_committed_file() {
    let hand = HandAsset::default_hand(HandSide::Right).unwrap();
    let set = generate::generate(&hand, 100, 0, |_, _| {}).unwrap();
    assert!(set.to_json() == include_str!("../../poses/key_poses.json"), "regenerated key poses differ from poses/key_poses.json");
}

#[test]
fn the_fist_flexes_past_the_flat_hand_by_tens_of_degrees() {
    let fist = poses::default_key_poses().get("fist").unwrap().clone();
    let mcp = fist.joints[10].flexion;
    assert!(mcp > 30.0, "the fist's index MCP flexion is only {mcp}°");
}
