//! Regions of a hand's surface that get their own material, computed from the asset's rest
//! pose and skeleton (geometry stays in Rust; the worker only reads per-vertex values).

use nalgebra::Vector3;

use crate::assets::HandAsset;

/// Share of the distal phalanx, from its head, where the nail begins.
const NAIL_START: f64 = 0.4;
/// Half the angle around the finger's dorsal direction that the nail covers (degrees).
const NAIL_HALF_ANGLE_DEG: f64 = 50.0;

fn position(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// Per vertex, the rest-pose distance (m) from the wrist joint toward the elbow (the head of
/// the bone playing the `forearm` role) along the forearm, negative on the hand; `-∞`
/// everywhere for a hand without a forearm bone.
pub fn arm_coordinate(asset: &HandAsset) -> Vec<f32> {
    let bone = |role: &str| asset.joints.bone(role).map(|b| asset.skeleton.bones[b].head);
    match (bone("wrist"), bone("forearm")) {
        (Some(wrist), Some(elbow)) => {
            let axis = (elbow - wrist).normalize();
            asset.mesh.positions.iter().map(|p| (position(p) - wrist).dot(&axis) as f32).collect()
        }
        _ => vec![f32::NEG_INFINITY; asset.mesh.positions.len()],
    }
}

/// Per vertex, 1 on a fingernail and 0 elsewhere: vertices skinned mostly to a distal
/// phalanx (the bones of the thumb's IP and the fingers' DIP joints, MakeHuman's `finger1-3`
/// … `finger5-3`), past `NAIL_START` of its length, within
/// `NAIL_HALF_ANGLE_DEG` of its dorsal direction. Flexion about a bone's x axis curls the
/// finger toward the palm, i.e. toward the bone's +z, so the back of the finger is −z (for
/// the mirrored left hand too, whose bone frames are the mirrored ones).
pub fn nail_weight(asset: &HandAsset) -> Vec<f32> {
    let distal: Vec<Option<usize>> = ["thumb_ip", "index_dip", "middle_dip", "ring_dip", "little_dip"].map(|role| asset.joints.bone(role)).into();
    let cos_limit = NAIL_HALF_ANGLE_DEG.to_radians().cos();
    asset
        .mesh
        .positions
        .iter()
        .zip(&asset.skin)
        .map(|(p, skin)| {
            let k = (0..4).max_by(|&a, &b| skin.weights[a].total_cmp(&skin.weights[b])).expect("four slots");
            let bone = usize::from(skin.bones[k]);
            if !distal.contains(&Some(bone)) {
                return 0.0;
            }
            let b = &asset.skeleton.bones[bone];
            let (axis, length) = ((b.tail - b.head).normalize(), (b.tail - b.head).norm());
            let along = (position(p) - b.head).dot(&axis);
            let radial = position(p) - b.head - axis * along;
            let dorsal = -(b.frame * Vector3::z());
            let on_back = radial.try_normalize(1e-9).is_some_and(|r| r.dot(&dorsal) > cos_limit);
            f32::from(u8::from(along > NAIL_START * length && on_back))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::skinning::{Pose, Shape};
    use crate::assets::HandSide;

    #[test]
    fn every_finger_has_a_nail_on_its_back_mirrored_between_the_hands() {
        let [left, right] = [HandSide::Left, HandSide::Right].map(|s| HandAsset::default_hand(s).unwrap());
        let (l, r) = (nail_weight(&left), nail_weight(&right));
        // The left hand is the exact mirror of the right, vertex for vertex.
        assert_eq!(l, r);
        for f in 1..=5 {
            let bone = right.skeleton.index_of(&format!("finger{f}-3")).unwrap() as u16;
            let nail = (0..r.len()).filter(|&v| r[v] > 0.0 && right.skin[v].bones.contains(&bone)).count();
            assert!((5..150).contains(&nail), "finger {f}: {nail} nail vertices");
        }
        // The back of the fingers: making a fist moves the fingertips toward the palm side,
        // away from where the nails' outward normals point.
        let fist = crate::poses::default_key_poses().poses.into_iter().find(|p| p.name == "fist").unwrap();
        let curled = right.pose(&fist.pose(&right), &Shape::default());
        let rest = right.pose(&Pose::rest(right.skeleton.bones.len()), &Shape::default());
        let palmward: Vector3<f64> = [4, 8, 12, 16, 20].iter().map(|&k| position(&curled.keypoints[k]) - position(&rest.keypoints[k])).sum();
        let normals = right.mesh.vertex_normals();
        let mean: Vector3<f64> = (0..r.len()).filter(|&v| r[v] > 0.0).map(|v| normals[v]).sum();
        assert!(mean.normalize().dot(&palmward.normalize()) < -0.5, "nail normals {mean} against the fist's palmward motion {palmward}");
    }
}
