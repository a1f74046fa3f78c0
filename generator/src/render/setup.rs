//! The scene setup of a worker, built from synthgen's own data: a hand asset becomes a
//! [`MeshSetup`], a rig camera a [`CameraSetup`]. Kept apart from [`super::protocol`], which
//! only defines the messages and their framing, so the wire format does not depend on how
//! assets and rigs are modelled.

use nalgebra::Point2;

use super::protocol::{CameraSetup, MeshSetup, ZFromRay};
use super::{regions, MASK_LEFT, MASK_RIGHT};
use crate::assets::{HandAsset, HandSide};
use crate::rig::{unproject, Camera, CameraModel};

impl MeshSetup {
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
