//! Blender camera settings that make Cycles render exactly the pixels of a Rust [`Camera`].
//!
//! [`blender_camera`] returns the values to assign; the Blender worker sets them and decides
//! nothing. The derivation below follows the Cycles sources (Blender 4.5 line):
//! `intern/cycles/kernel/camera/camera.h` (`camera_sample`, `camera_sample_perspective`,
//! `camera_sample_panorama`), `intern/cycles/kernel/camera/projection.h`
//! (`fisheye_equidistant_to_direction`), `intern/cycles/blender/camera.cpp`
//! (`blender_camera_viewplane`, `blender_camera_matrix`, `blender_camera_sync`),
//! `intern/cycles/scene/camera.cpp` (`Camera::update`: raster → NDC → screen → camera) and
//! `intern/cycles/util/math_cdf.cpp` (the pixel-filter table, symmetric about 0.5).
//!
//! # Raster coordinates
//! Cycles samples pixel `(i, j)` (j counted from the *bottom* row, Blender's image origin) at
//! raster `(i + 0.5 + δx, j + 0.5 + δy)` with the filter offsets δ symmetric about 0, so a
//! pixel's centre is raster `(i + 0.5, j + 0.5)`. In OpenCV pixels (origin at the centre of
//! the top-left pixel, v down), `u = x_raster − 0.5` and `v = H − y_raster − 0.5`.
//!
//! # Camera axes
//! Blender's camera object looks down its local −z with +y up and +x right; OpenCV looks down
//! +z with y down. So `matrix_world = world_from_camera · diag(1, −1, −1)` (a rotation of 180°
//! about x), for both camera types: Cycles turns the perspective camera with `scale(1, 1, −1)`
//! and the panoramic one with the fixed matrix `(x, y, z) ↦ (−y, z, −x)` from its
//! "+x forward" panorama frame, which lands on the same Blender camera axes.
//!
//! # Perspective (pinhole)
//! With `sensor_fit = 'HORIZONTAL'`, pixel aspect 1 and `a = W/H`, Cycles' viewplane is
//! `x ∈ [−a, a] + 2a·shift_x`, `y ∈ [−1, 1] + 2a·shift_y`, the screen-to-camera map divides
//! by `tan(fov/2)` with `fov = 2·atan(sensor_width / (2·lens·a))`, and raster x spans the
//! viewplane over `W` pixels (y over `H`, bottom up). Solving for OpenCV intrinsics:
//!
//! ```text
//! fx = fy = W · lens / sensor_width
//! cx = (W − 1)/2 − W · shift_x
//! cy = (H − 1)/2 + W · shift_y        (shift_y is also in units of the width)
//! ```
//! hence `lens = fx · sensor_width / W`, `shift_x = ((W − 1)/2 − cx) / W`,
//! `shift_y = (cy − (H − 1)/2) / W`. This holds for landscape and portrait images alike
//! because the fit is forced to horizontal. Restriction: square pixels, `fx = fy`.
//!
//! # Panoramic fisheye equidistant
//! For panoramic cameras the viewplane is the unit square (plus shift), so a raster position
//! maps to `s = x_raster / W`, `t = y_raster / H`. `fisheye_equidistant_to_direction(s, t, fov)`
//! computes `a = 2s − 1`, `b = 2t − 1`, `r = √(a² + b²)` (no ray, i.e. black, when `r > 1`),
//! `θ = r · fov / 2`, and the direction `(cos θ, −(a/r) sin θ, (b/r) sin θ)` in its +x-forward
//! frame, which is `((a/r) sin θ, −(b/r) sin θ, cos θ)` in OpenCV camera axes. In OpenCV
//! pixels `a = (u − (W − 1)/2) / (W/2)` and `−b = (v − (H − 1)/2) / (H/2)`, so this is exactly
//! the equidistant model of [`crate::rig::projection`] with
//!
//! ```text
//! fx = W / fisheye_fov,  fy = H / fisheye_fov,  cx = (W − 1)/2,  cy = (H − 1)/2,
//! fov_max = fisheye_fov   (θ ≤ fov/2 ⇔ r ≤ 1: the image circle is inscribed in the image)
//! ```
//! Restrictions: the principal point at the image centre (`shift_x = shift_y = 0`; recent
//! Cycles offsets the panoramic viewplane by the shift too, but this conversion does not rely
//! on it), `fov_max = W/fx = H/fy` (square pixels therefore need a square image), and
//! `fisheye_fov ≥ 10°` (Blender's lower limit). `lens`, `sensor_*` and `sensor_fit` are
//! ignored by this panorama type.
//!
//! # What the worker must also set
//! `scene.render.resolution_x/_y` from [`BlenderCamera`], `resolution_percentage = 100`,
//! `pixel_aspect_x = pixel_aspect_y = 1`, no border render, and a `clip_start` below the
//! nearest hand distance. Blender stores these values as 32-bit floats, which moves a pixel
//! by less than 1e-4 px at these sizes.

use nalgebra::{Isometry3, Matrix4};
use serde::{Deserialize, Serialize};

use crate::rig::{Camera, CameraModel};

/// The sensor width used for every perspective camera: Blender's default full-frame 36 mm.
/// Any value works (only `lens / sensor_width` matters); keeping the default keeps the
/// `lens` value familiar.
pub const SENSOR_WIDTH_MM: f64 = 36.0;

/// Relative tolerance for the equalities a camera must satisfy to be rendered exactly.
const RELATIVE_TOLERANCE: f64 = 1e-6;

/// Blender's lower limit of `Camera.fisheye_fov`, radians (10°).
const MIN_FISHEYE_FOV: f64 = 0.1745;

/// Blender's lower limit of `Camera.lens`, millimetres.
const MIN_LENS_MM: f64 = 1.0;

/// Everything the Blender worker sets for one camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlenderCamera {
    /// `scene.render.resolution_x` when rendering this camera.
    pub resolution_x: u32,
    /// `scene.render.resolution_y` when rendering this camera.
    pub resolution_y: u32,
    /// The camera object's `matrix_world`, row-major (`mathutils.Matrix(matrix_world)`).
    pub matrix_world: [[f64; 4]; 4],
    /// Properties of the camera datablock (`bpy.types.Camera`), named exactly as in bpy so
    /// the worker can assign them one by one.
    pub data: BlenderCameraData,
}

/// The camera datablock's properties; serialised with the bpy names, `type` included.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type")]
pub enum BlenderCameraData {
    /// A pinhole camera (`type = 'PERSP'`).
    #[serde(rename = "PERSP")]
    Perspective {
        /// Focal length in millimetres.
        lens: f64,
        /// Sensor width in millimetres.
        sensor_width: f64,
        /// Always horizontal, so that `lens` and both shifts are relative to the image width.
        sensor_fit: SensorFit,
        /// Principal point offset in units of the image width: `((W − 1)/2 − cx) / W`.
        shift_x: f64,
        /// Principal point offset, also in units of the width: `(cy − (H − 1)/2) / W`.
        shift_y: f64,
    },
    /// An equidistant fisheye (`type = 'PANO'`, Cycles' panoramic camera).
    #[serde(rename = "PANO")]
    Panoramic {
        /// Always the equidistant fisheye.
        panorama_type: PanoramaType,
        /// Radians.
        fisheye_fov: f64,
        /// Always 0: reset explicitly so a reused datablock carries no shift.
        shift_x: f64,
        /// Always 0.
        shift_y: f64,
    },
}

/// `Camera.sensor_fit`; only horizontal is used (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SensorFit {
    /// The sensor width spans the image width, whatever the image's aspect.
    #[serde(rename = "HORIZONTAL")]
    Horizontal,
}

/// `Camera.panorama_type`; only the equidistant fisheye is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PanoramaType {
    /// Distance from the image centre proportional to the ray's angle from the optical axis,
    /// `fisheye_fov / 2` at the inscribed image circle.
    #[serde(rename = "FISHEYE_EQUIDISTANT")]
    FisheyeEquidistant,
}

/// A camera that Cycles cannot render exactly, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("camera `{camera}` cannot be rendered exactly by Cycles: {reason}")]
pub struct BlenderError {
    /// The rig camera's name.
    pub camera: String,
    /// The condition that fails, with the values found and those needed.
    pub reason: String,
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= RELATIVE_TOLERANCE * a.abs().max(b.abs())
}

/// The Blender settings for `camera` at the pose `world_from_camera` (OpenCV axes, e.g. from
/// [`crate::rig::Rig::world_from_camera`]). The world frame is passed through unchanged: Blender's
/// world is the frame the vertices are given in.
pub fn blender_camera(camera: &Camera, world_from_camera: &Isometry3<f64>) -> Result<BlenderCamera, BlenderError> {
    let k = camera.intrinsics();
    let fail = |reason: String| BlenderError { camera: camera.name().to_string(), reason };
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    let data = match camera.model() {
        CameraModel::Pinhole => {
            if !close(k.fx, k.fy) {
                return Err(fail(format!("Cycles' perspective camera has square pixels, so fx must equal fy (fx = {}, fy = {})", k.fx, k.fy)));
            }
            let lens = k.fx * SENSOR_WIDTH_MM / w;
            if lens < MIN_LENS_MM {
                return Err(fail(format!(
                    "fx = {} px gives lens = {lens:.3} mm for a {SENSOR_WIDTH_MM} mm sensor, below Blender's minimum of {MIN_LENS_MM} mm (the field of view is too wide for a pinhole)",
                    k.fx
                )));
            }
            BlenderCameraData::Perspective {
                lens,
                sensor_width: SENSOR_WIDTH_MM,
                sensor_fit: SensorFit::Horizontal,
                shift_x: (0.5 * (w - 1.0) - k.cx) / w,
                shift_y: (k.cy - 0.5 * (h - 1.0)) / w,
            }
        }
        CameraModel::FisheyeEquidistant { fov_max_deg } => {
            let fov = fov_max_deg.to_radians();
            let (centre_x, centre_y) = (0.5 * (w - 1.0), 0.5 * (h - 1.0));
            if (k.cx - centre_x).abs() > 1e-6 || (k.cy - centre_y).abs() > 1e-6 {
                return Err(fail(format!(
                    "Cycles' equidistant fisheye is centred: the principal point must be ({centre_x}, {centre_y}), got ({}, {})",
                    k.cx, k.cy
                )));
            }
            if !close(k.fx * fov, w) || !close(k.fy * fov, h) {
                return Err(fail(format!(
                    "Cycles' equidistant fisheye inscribes its {fov_max_deg}° image circle in the image, so fx must be width/fov = {:.6} and fy height/fov = {:.6} (got fx = {}, fy = {})",
                    w / fov,
                    h / fov,
                    k.fx,
                    k.fy
                )));
            }
            if fov < MIN_FISHEYE_FOV {
                return Err(fail(format!("fov_max_deg = {fov_max_deg} is below Blender's minimum fisheye_fov of 10°")));
            }
            BlenderCameraData::Panoramic { panorama_type: PanoramaType::FisheyeEquidistant, fisheye_fov: fov, shift_x: 0.0, shift_y: 0.0 }
        }
    };
    let opencv_to_blender_axes = Matrix4::from_diagonal(&nalgebra::Vector4::new(1.0, -1.0, -1.0, 1.0));
    let m = world_from_camera.to_homogeneous() * opencv_to_blender_axes;
    Ok(BlenderCamera {
        resolution_x: k.width,
        resolution_y: k.height,
        matrix_world: std::array::from_fn(|row| std::array::from_fn(|col| m[(row, col)])),
        data,
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Matrix3, Matrix4, Point2, Translation3, UnitQuaternion, Vector3};

    use super::*;
    use crate::rig::{presets, unproject, Camera, CameraModel, Intrinsics};

    /// The world direction Cycles traces for a raster position, transcribed from the Cycles
    /// sources named in the module docs (None: Cycles traces no ray there).
    fn cycles_ray(bc: &BlenderCamera, raster_x: f64, raster_y: f64) -> Option<Vector3<f64>> {
        let (w, h) = (f64::from(bc.resolution_x), f64::from(bc.resolution_y));
        let mw = Matrix4::from_fn(|r, c| bc.matrix_world[r][c]);
        let rotation: Matrix3<f64> = mw.fixed_view::<3, 3>(0, 0).into();
        let local = match bc.data {
            BlenderCameraData::Perspective { lens, sensor_width, sensor_fit: SensorFit::Horizontal, shift_x, shift_y } => {
                // blender_camera_viewplane, horizontal fit, pixel aspect 1.
                let aspectratio = w / h;
                let (dx, dy) = (2.0 * aspectratio * shift_x, 2.0 * aspectratio * shift_y);
                let (left, right, bottom, top) = (-aspectratio + dx, aspectratio + dx, -1.0 + dy, 1.0 + dy);
                let fov = 2.0 * (0.5 * sensor_width / lens / aspectratio).atan();
                // Camera::update: raster → NDC → screen; inverse of projection_perspective.
                let sx = left + raster_x / w * (right - left);
                let sy = bottom + raster_y / h * (top - bottom);
                let t = (0.5 * fov).tan();
                let p = Vector3::new(sx * t, sy * t, 1.0);
                // blender_camera_matrix: tfm · scale(1, 1, −1).
                Vector3::new(p.x, p.y, -p.z)
            }
            BlenderCameraData::Panoramic { fisheye_fov, shift_x, shift_y, .. } => {
                let (u, v) = (shift_x + raster_x / w, shift_y + raster_y / h);
                // fisheye_equidistant_to_direction.
                let (a, b) = ((u - 0.5) * 2.0, (v - 0.5) * 2.0);
                let r = a.hypot(b);
                if r > 1.0 {
                    return None;
                }
                let theta = r * fisheye_fov * 0.5;
                let mut phi = if r != 0.0 { (a / r).clamp(-1.0, 1.0).acos() } else { 0.5 * std::f64::consts::PI };
                if b < 0.0 {
                    phi = -phi;
                }
                let d = Vector3::new(theta.cos(), -phi.cos() * theta.sin(), phi.sin() * theta.sin());
                // blender_camera_matrix for panoramas: (x, y, z) ↦ (−y, z, −x).
                Vector3::new(-d.y, d.z, -d.x)
            }
        };
        Some((rotation * local).normalize())
    }

    /// Compares our rays with Cycles' all over the image.
    fn assert_matches_cycles(camera: &Camera, world_from_camera: &Isometry3<f64>) {
        let bc = blender_camera(camera, world_from_camera).unwrap();
        let k = camera.intrinsics();
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        let mut traced = 0;
        // A 21×21 grid of raster positions across the whole image, edges included.
        for j in 0..21 {
            for i in 0..21 {
                let raster = (w * (f64::from(i) + 0.5) / 21.0, h * (f64::from(j) + 0.5) / 21.0);
                let pixel = Point2::new(raster.0 - 0.5, h - raster.1 - 0.5);
                let ours = unproject(camera, &pixel).map(|d| world_from_camera.rotation * d.into_inner());
                let theirs = cycles_ray(&bc, raster.0, raster.1);
                match (ours, theirs) {
                    (Some(a), Some(b)) => {
                        assert!((a - b).norm() < 1e-9, "{}: pixel {pixel}: ours {a}, Cycles {b}", camera.name());
                        traced += 1;
                    }
                    (None, None) => {}
                    (a, b) => panic!("{}: pixel {pixel}: ours {a:?}, Cycles {b:?}", camera.name()),
                }
            }
        }
        assert!(traced > 200, "{}: only {traced} rays compared", camera.name());
    }

    fn pose() -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(0.3, -1.2, 0.8), UnitQuaternion::from_euler_angles(0.3, -0.7, 2.1))
    }

    fn test_camera(model: CameraModel, intrinsics: Intrinsics) -> Camera {
        Camera { name: "test".into(), model, intrinsics, rig_from_camera: Isometry3::identity() }
    }

    #[test]
    fn pinhole_settings_trace_the_same_rays_as_the_rust_model() {
        // Landscape and portrait, centred and off-centre principal points.
        for k in [
            Intrinsics::centred(640, 480, 260.0, 260.0),
            Intrinsics { fx: 500.0, fy: 500.0, cx: 300.25, cy: 270.5, width: 640, height: 480 },
            Intrinsics { fx: 410.0, fy: 410.0, cx: 150.0, cy: 330.0, width: 320, height: 640 },
        ] {
            assert_matches_cycles(&test_camera(CameraModel::Pinhole, k), &pose());
        }
    }

    #[test]
    fn fisheye_settings_trace_the_same_rays_as_the_rust_model() {
        for (w, h, fov_deg) in [(640u32, 640u32, 150.0f64), (512, 384, 200.0)] {
            let fov = fov_deg.to_radians();
            let k = Intrinsics::centred(w, h, f64::from(w) / fov, f64::from(h) / fov);
            assert_matches_cycles(&test_camera(CameraModel::FisheyeEquidistant { fov_max_deg: fov_deg }, k), &pose());
        }
    }

    #[test]
    fn every_preset_camera_converts_and_matches() {
        for preset in presets() {
            let rig = preset.rig();
            for camera in rig.cameras() {
                assert_matches_cycles(camera, &rig.world_from_camera(camera, &pose()));
            }
        }
    }

    #[test]
    fn the_camera_looks_down_blender_minus_z_with_image_up_along_plus_y() {
        let camera = test_camera(CameraModel::Pinhole, Intrinsics::centred(64, 48, 50.0, 50.0));
        let world_from_camera = Isometry3::translation(1.0, 2.0, 3.0);
        let bc = blender_camera(&camera, &world_from_camera).unwrap();
        // OpenCV forward (+z) is Blender's −z column negated; OpenCV down (+y) is Blender's −y.
        assert_eq!(bc.matrix_world, [[1.0, 0.0, 0.0, 1.0], [0.0, -1.0, 0.0, 2.0], [0.0, 0.0, -1.0, 3.0], [0.0, 0.0, 0.0, 1.0]]);
        let json = serde_json::to_value(&bc.data).unwrap();
        assert_eq!(json["type"], "PERSP");
        assert_eq!(json["sensor_fit"], "HORIZONTAL");
        assert!((json["lens"].as_f64().unwrap() - 50.0 * 36.0 / 64.0).abs() < 1e-12);
    }

    #[test]
    fn cameras_cycles_cannot_render_exactly_are_rejected() {
        let reject = |model, k| blender_camera(&test_camera(model, k), &Isometry3::identity()).unwrap_err().reason;
        let pinhole = CameraModel::Pinhole;
        assert!(reject(pinhole, Intrinsics::centred(640, 480, 300.0, 310.0)).contains("fx must equal fy"));
        assert!(reject(pinhole, Intrinsics::centred(640, 480, 10.0, 10.0)).contains("minimum"));
        let fisheye = CameraModel::FisheyeEquidistant { fov_max_deg: 180.0 };
        let f = 640.0 / std::f64::consts::PI;
        let off_centre = Intrinsics { cx: 300.0, ..Intrinsics::centred(640, 640, f, f) };
        assert!(reject(fisheye, off_centre).contains("centred"));
        assert!(reject(fisheye, Intrinsics::centred(640, 640, 250.0, 250.0)).contains("inscribes"));
        let tiny = CameraModel::FisheyeEquidistant { fov_max_deg: 5.0 };
        let f = 640.0 / 5f64.to_radians();
        assert!(reject(tiny, Intrinsics::centred(640, 640, f, f)).contains("10°"));
    }
}
