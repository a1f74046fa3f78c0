//! Turning loaded parts into a [`HandAsset`], with the checks every hand
//! file gets: skin present and sane, keypoints resolvable (by the joint names,
//! [`super::joint_map`]), geometry finite.

use std::path::Path;

use handmesh::TriMesh;

use super::joint_map::{self, JointMap};
use super::{AssetError, HandAsset, HandSide, Keypoint, ShapeTarget, Skeleton, SkinInfluences, KEYPOINT_NAMES};

/// How far a vertex's skin weights may sum from 1.
const WEIGHT_SUM_TOLERANCE: f32 = 0.01;

/// Builds and validates an asset from welded parts. Skin weights must sum to 1 per
/// vertex (within [`WEIGHT_SUM_TOLERANCE`]); vertices with more than four influences keep
/// the four largest (renormalised) with a warning. Keypoints come
/// from `joint_map` when one is given, else from the file (`keypoints`), else from the
/// joint names.
#[allow(clippy::too_many_arguments)]
pub(crate) fn assemble(
    path: &Path,
    side: HandSide,
    mesh: TriMesh,
    corner_uvs: Vec<[[f32; 2]; 3]>,
    influences: Vec<Vec<(u16, f32)>>,
    skeleton: Skeleton,
    keypoints: Option<Vec<Keypoint>>,
    shape_targets: Vec<ShapeTarget>,
    attribution: String,
    joint_map: Option<&JointMap>,
) -> Result<HandAsset, AssetError> {
    let invalid = |problem: String| AssetError::Invalid { path: path.to_path_buf(), problem };
    if mesh.positions.is_empty() || mesh.triangles.is_empty() {
        return Err(invalid("the mesh is empty".into()));
    }
    if skeleton.bones.is_empty() {
        return Err(invalid("the skin has no joints".into()));
    }
    let mut truncated = 0;
    let mut skin = Vec::with_capacity(influences.len());
    for (v, mut inf) in influences.into_iter().enumerate() {
        if let Some(&(b, _)) = inf.iter().find(|(b, _)| *b as usize >= skeleton.bones.len()) {
            return Err(invalid(format!("vertex {v} is weighted to joint {b}, but the skin has {} joints", skeleton.bones.len())));
        }
        if inf.iter().any(|(_, w)| !w.is_finite() || *w < 0.0) {
            return Err(invalid(format!("vertex {v} has a negative or non-finite skin weight: {inf:?}")));
        }
        // glTF asks for weights that sum to 1; 8-bit normalised weights miss it by a few 1/255.
        let total: f32 = inf.iter().map(|(_, w)| w).sum();
        if total > 0.0 && (total - 1.0).abs() > WEIGHT_SUM_TOLERANCE {
            let named: Vec<String> = inf.iter().map(|&(b, w)| format!("{} {w}", skeleton.bones[usize::from(b)].name)).collect();
            return Err(invalid(format!("the skin weights of vertex {v} sum to {total}, not 1: {}", named.join(", "))));
        }
        inf.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        if inf.len() > 4 {
            truncated += 1;
            inf.truncate(4);
        }
        let total: f32 = inf.iter().map(|(_, w)| w).sum();
        if total <= 0.0 {
            return Err(invalid(format!("vertex {v} has no skin weight")));
        }
        let mut s = SkinInfluences::default();
        for (k, (b, w)) in inf.into_iter().enumerate() {
            s.bones[k] = b;
            s.weights[k] = w / total;
        }
        skin.push(s);
    }
    if truncated > 0 {
        eprintln!("warning: {}: {truncated} vertices had more than 4 skin influences; kept the 4 largest, renormalised", path.display());
    }
    let stored = match keypoints {
        Some(k) => {
            let k: [Keypoint; 21] = k.try_into().map_err(|k: Vec<_>| invalid(format!("{} keypoints given, expected 21", k.len())))?;
            for (i, kp) in k.iter().enumerate() {
                let ok = match *kp {
                    Keypoint::BoneHead(b) => b < skeleton.bones.len(),
                    Keypoint::Vertex(v) => (v as usize) < mesh.positions.len(),
                };
                if !ok {
                    return Err(invalid(format!("keypoint {} ({}) refers to {kp:?}, which does not exist", i, KEYPOINT_NAMES[i])));
                }
            }
            Some(k)
        }
        None => None,
    };
    let (keypoints, joints) = joint_map::keypoints_and_mapping(path, side, &mesh, &skin, &skeleton, stored, joint_map)?;
    for t in &shape_targets {
        if t.vertex_offsets.len() != mesh.positions.len() || t.head_offsets.len() != skeleton.bones.len() {
            return Err(invalid(format!("shape target {} does not match the mesh and skeleton sizes", t.name)));
        }
    }
    let asset = HandAsset { side, mesh, corner_uvs, skin, skeleton, keypoints, joints, shape_targets, attribution };
    validate(&asset).map_err(invalid)?;
    Ok(asset)
}

/// The invariants of a hand asset; the message says which one fails.
pub fn validate(asset: &HandAsset) -> Result<(), String> {
    let n = asset.mesh.positions.len();
    if let Some(i) = asset.mesh.positions.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(format!("vertex {i} has a non-finite position"));
    }
    if let Some(t) = asset.mesh.triangles.iter().position(|t| t.iter().any(|&v| v as usize >= n)) {
        return Err(format!("triangle {t} refers to a vertex beyond the {n} vertices"));
    }
    if asset.skin.len() != n || asset.corner_uvs.len() != asset.mesh.triangles.len() {
        return Err("skin or UV arrays do not match the mesh".into());
    }
    for (v, s) in asset.skin.iter().enumerate() {
        let sum: f32 = s.weights.iter().sum();
        if (sum - 1.0).abs() > 1e-4 {
            return Err(format!("skin weights of vertex {v} sum to {sum}, not 1"));
        }
    }
    Ok(())
}
