//! The scene setup of a worker, built from synthgen's own data: a hand asset becomes a
//! [`MeshSetup`], a rig camera a [`CameraSetup`]. Kept apart from [`super::protocol`], which
//! only defines the messages and their framing, so the wire format does not depend on how
//! assets and rigs are modelled.

use nalgebra::Point2;

use super::protocol::{CameraSetup, MeshSetup, SurfaceRegions, ZFromRay};
use super::{regions, MASK_LEFT, MASK_LEFT_ARM, MASK_RIGHT, MASK_RIGHT_ARM, MASK_TORSO};
use crate::assets::{HandAsset, HandSide};
use crate::body::{ArmMesh, Torso};
use crate::rig::{unproject, Camera, CameraModel};

impl MeshSetup {
    /// Every mesh of the scene of the hand `assets` (`[left, right]`), in the order of a
    /// frame's positions ([`crate::pipeline::PixelStage::request`]): both hands, then the arm
    /// beyond each hand's cut that has one ([`ArmMesh`]), then the torso between them where
    /// both have ([`Torso`]).
    pub fn scene_meshes(assets: &[HandAsset; 2]) -> Vec<MeshSetup> {
        let hands: Vec<MeshSetup> = assets.iter().map(MeshSetup::from_hand).collect();
        let arm_meshes = assets.each_ref().map(ArmMesh::new);
        let arms: Vec<MeshSetup> = assets
            .iter()
            .zip(&hands)
            .zip(&arm_meshes)
            .filter_map(|((asset, hand), arm)| arm.as_ref().map(|arm| MeshSetup::from_arm(asset, &hand.regions, arm)))
            .collect();
        let torso = Torso::between(arm_meshes.each_ref().map(Option::is_some)).map(|torso| MeshSetup::from_torso(&torso));
        hands.into_iter().chain(arms).chain(torso).collect()
    }

    /// The torso, `torso` with mask value 5, in its rest pose (the arms as the asset has them),
    /// without texture coordinates or skin values: the sequence's shirt covers it wholly
    /// ([`crate::render::look::shirt_params`]).
    pub fn from_torso(torso: &Torso) -> MeshSetup {
        let rest_positions = torso.rest_positions();
        MeshSetup {
            name: "torso".to_owned(),
            pass_index: MASK_TORSO,
            triangles: torso.triangles().to_vec(),
            corner_uvs: vec![[0.0; 2]; 3 * torso.triangles().len()],
            regions: SurfaceRegions::plain(rest_positions.len()),
            rest_positions,
        }
    }

    /// The mesh of a hand asset in its rest pose: `hand_left` with mask value 1 or
    /// `hand_right` with 2.
    pub fn from_hand(asset: &HandAsset) -> MeshSetup {
        let (name, pass_index) = match asset.side {
            HandSide::Left => ("hand_left", MASK_LEFT),
            HandSide::Right => ("hand_right", MASK_RIGHT),
        };
        MeshSetup {
            name: name.to_owned(),
            pass_index,
            triangles: asset.mesh.triangles.clone(),
            corner_uvs: asset.corner_uvs.iter().flatten().copied().collect(),
            rest_positions: asset.mesh.positions.clone(),
            regions: regions::surface_regions(asset),
        }
    }

    /// The arm beyond `asset`'s cut: `arm_left` with mask value 3 or `arm_right` with 4. Each
    /// of its vertices takes the UV and the skin values (`hand`, the asset's regions) of the
    /// cut vertex its column starts at, with the distance along the arm growing on past the
    /// cut (so a sleeve covers it all).
    pub fn from_arm(asset: &HandAsset, hand: &SurfaceRegions, arm: &ArmMesh) -> MeshSetup {
        let (name, pass_index) = match asset.side {
            HandSide::Left => ("arm_left", MASK_LEFT_ARM),
            HandSide::Right => ("arm_right", MASK_RIGHT_ARM),
        };
        let mut uv_of = vec![[0.0; 2]; asset.mesh.positions.len()];
        for (triangle, uvs) in asset.mesh.triangles.iter().zip(&asset.corner_uvs).rev() {
            for (&v, &uv) in triangle.iter().zip(uvs) {
                uv_of[v as usize] = uv; // The first corner's UV wins where a seam splits a vertex.
            }
        }
        let columns: Vec<usize> = arm.column_vertices().map(|v| v as usize).collect();
        MeshSetup {
            name: name.to_owned(),
            pass_index,
            triangles: arm.triangles().to_vec(),
            corner_uvs: arm.triangles().iter().flatten().map(|&v| uv_of[columns[v as usize]]).collect(),
            rest_positions: arm.rest_positions().to_vec(),
            regions: SurfaceRegions {
                arm: columns.iter().zip(arm.distance_from_cut()).map(|(&c, d)| hand.arm[c] + d).collect(),
                ..hand.select(&columns)
            },
        }
    }
}

impl CameraSetup {
    /// The setup of a rig camera: its name, and for a fisheye the depth factors computed
    /// with the rig's own unprojection at each pixel centre.
    pub fn for_camera(camera: &Camera) -> CameraSetup {
        let z_from_ray = match camera.model() {
            CameraModel::Pinhole => None,
            CameraModel::FisheyeEquidistant { .. } => {
                let k = camera.intrinsics();
                let factors = (0..k.height)
                    .flat_map(|v| (0..k.width).map(move |u| (u, v)))
                    .map(|(u, v)| {
                        let pixel = Point2::new(f64::from(u), f64::from(v));
                        unproject(camera, &pixel).map_or(0.0, |ray| ray.z as f32)
                    })
                    .collect();
                Some(ZFromRay { width: k.width, height: k.height, factors })
            }
        };
        CameraSetup { name: camera.name().to_owned(), z_from_ray }
    }
}
