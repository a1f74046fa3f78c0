//! Camera rigs: the cameras a frame is seen through, and how points reach their pixels.
//!
//! A [`Rig`] is a named, validated set of [`Camera`]s with one [`Mounting`]: fixed to the
//! headset ([`Mounting::HeadMounted`], the egocentric case) or fixed in the world
//! ([`Mounting::Static`], studio cameras). Each camera has a [`CameraModel`] (pinhole, or
//! equidistant fisheye r = f·θ exactly as Blender Cycles renders it), [`Intrinsics`] in pixels
//! and its pose in the rig frame.
//!
//! - [`projection`] holds the only implementation of projection and unprojection; labels,
//!   tests and the model's 2D loss all go through it.
//! - [`mod@presets`] holds the built-in rigs (`stereo-headset`, the default; `quad-headset`;
//!   `studio-18`) and resolves a user's `NAME|FILE` argument.
//! - [`mod@file`] reads custom rigs from TOML or JSON and validates them with errors that name the
//!   file, the camera and the field.
//!
//! Nothing here knows Blender: [`crate::render::camera`] converts a camera into the Cycles
//! settings that render the same pixels.
//!
//! # Conventions
//!
//! - Units are metres and pixels; angles in files are degrees.
//! - Camera frame: OpenCV (x right, y down, z forward, out of the lens).
//! - Head frame: the same axes as a camera that looks straight ahead (x right, y down,
//!   z forward), origin at the centre of the headset's front plate, at eye height.
//! - Pixel coordinates: OpenCV, i.e. `(u, v)` with the origin at the *centre* of the top-left
//!   pixel, u to the right, v down. The image covers `[-0.5, width - 0.5] × [-0.5, height - 0.5]`
//!   and its centre is `((width - 1) / 2, (height - 1) / 2)`.
//! - Poses are written `a_from_b`: the isometry that maps coordinates in frame `b` to frame `a`
//!   (`p_a = a_from_b * p_b`).

pub mod file;
pub mod presets;
pub mod projection;

#[cfg(test)]
mod tests;

use std::fmt;
use std::str::FromStr;

use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

pub use file::{load_rig_file, CameraSpec, IntrinsicsSpec, PoseSpec, RigSpec};
pub use presets::{preset, presets, resolve, Preset, DEFAULT_PRESET};
pub use projection::{field_of_view, project, unproject};

/// How a camera maps directions to pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraModel {
    /// Ideal pinhole: `u = fx·x/z + cx`, `v = fy·y/z + cy`; sees only points with z > 0.
    Pinhole,
    /// Equidistant fisheye: the distance from the principal point grows linearly with the
    /// angle θ from the optical axis (r = f·θ). Sees the cone θ ≤ `fov_max_deg / 2`, the image
    /// circle; Cycles renders nothing outside it.
    FisheyeEquidistant {
        /// Full opening angle of the image circle in degrees, in (0, 360].
        fov_max_deg: f64,
    },
}

impl CameraModel {
    /// The names accepted in rig files, in the order they are documented.
    pub const NAMES: [&'static str; 2] = ["pinhole", "fisheye_equidistant"];

    /// The name used in rig files.
    pub fn name(&self) -> &'static str {
        match self {
            CameraModel::Pinhole => "pinhole",
            CameraModel::FisheyeEquidistant { .. } => "fisheye_equidistant",
        }
    }

    /// Half the opening angle of the image circle in radians, for fisheye models.
    pub fn fisheye_half_fov_rad(&self) -> Option<f64> {
        match self {
            CameraModel::Pinhole => None,
            CameraModel::FisheyeEquidistant { fov_max_deg } => Some(0.5 * fov_max_deg.to_radians()),
        }
    }
}

/// The kind of camera model named in a rig file, before its parameters are attached.
///
/// Parsed from a string (rather than by serde) so that an unknown name is reported with the
/// camera it belongs to and a suggestion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CameraModelKind {
    Pinhole,
    FisheyeEquidistant,
}

impl FromStr for CameraModelKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pinhole" => Ok(CameraModelKind::Pinhole),
            "fisheye_equidistant" => Ok(CameraModelKind::FisheyeEquidistant),
            other => {
                let hint = did_you_mean(other, CameraModel::NAMES.iter().copied()).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default();
                Err(format!("unknown camera model `{other}`{hint}, expected one of: {}", CameraModel::NAMES.join(", ")))
            }
        }
    }
}

/// Pixel intrinsics: focal lengths and principal point in pixels (OpenCV pixel convention,
/// see the module docs) and the image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Horizontal focal length in pixels.
    pub fx: f64,
    /// Vertical focal length in pixels.
    pub fy: f64,
    /// Principal point, horizontal, in pixels (the centre of the left pixel column is 0).
    pub cx: f64,
    /// Principal point, vertical, in pixels (the centre of the top pixel row is 0).
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Intrinsics with the principal point at the image centre.
    pub fn centred(width: u32, height: u32, fx: f64, fy: f64) -> Intrinsics {
        Intrinsics { fx, fy, cx: 0.5 * (f64::from(width) - 1.0), cy: 0.5 * (f64::from(height) - 1.0), width, height }
    }

    /// The camera matrix `K` in the dataset's pixel convention (origin at the image corner,
    /// SPEC.md), half a pixel from this type's pixel centres.
    pub fn spec_k(&self) -> [[f64; 3]; 3] {
        [[self.fx, 0.0, self.cx + 0.5], [0.0, self.fy, self.cy + 0.5], [0.0, 0.0, 1.0]]
    }

    /// Whether a pixel position lies on the image (inside its outer pixel edges).
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5 && pixel.x <= f64::from(self.width) - 0.5 && pixel.y >= -0.5 && pixel.y <= f64::from(self.height) - 0.5
    }
}

/// One validated camera of a rig.
///
/// Built only by validation ([`CameraSpec::validate`], a rig file, a preset), so its values are
/// finite and consistent. It serialises to and from the rig file form ([`CameraSpec`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CameraSpec", into = "CameraSpec")]
pub struct Camera {
    pub(crate) name: String,
    pub(crate) model: CameraModel,
    pub(crate) intrinsics: Intrinsics,
    pub(crate) rig_from_camera: Isometry3<f64>,
}

impl Camera {
    /// Unique name within its rig; also used in file names, so limited to `[A-Za-z0-9_-]`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// How the camera maps directions to pixels, with the fisheye's opening angle.
    pub fn model(&self) -> CameraModel {
        self.model
    }

    /// Focal lengths, principal point and image size, in pixels.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The camera's pose in the rig frame: the head frame for head-mounted rigs, the world
    /// frame for static rigs. Use [`Rig::world_from_camera`] for the pose in the world.
    pub fn rig_from_camera(&self) -> &Isometry3<f64> {
        &self.rig_from_camera
    }
}

/// What a rig's cameras are fixed to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mounting {
    /// Cameras move with the head; their poses are given in the head frame.
    HeadMounted,
    /// Cameras are fixed in the world (a capture studio); their poses are given in the world
    /// frame and the head pose does not move them.
    Static,
}

impl fmt::Display for Mounting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Mounting::HeadMounted => "head_mounted",
            Mounting::Static => "static",
        })
    }
}

/// A validated camera rig: a non-empty list of uniquely named cameras and their mounting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RigSpec", into = "RigSpec")]
pub struct Rig {
    pub(crate) name: String,
    pub(crate) mounting: Mounting,
    pub(crate) cameras: Vec<Camera>,
}

impl Rig {
    /// The preset's or rig file's name, recorded with the dataset.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// What the cameras are fixed to, and so which frame [`Camera::rig_from_camera`] is in.
    pub fn mounting(&self) -> Mounting {
        self.mounting
    }

    /// The cameras in their file order; the order is the view order of every label and image.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// The camera with this name, if the rig has one.
    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// The same rig with every image resized by `scale` (sizes rounded, at least one pixel):
    /// focal lengths and principal points follow the exact per-axis size ratio, so each
    /// camera sees the same field of view. For quick previews and tests at tiny sizes.
    pub fn scaled(&self, scale: f64) -> Result<Rig, InvalidRig> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(InvalidRig::Field { camera: "*".into(), field: "scale", problem: format!("{scale}: expected a positive number") });
        }
        let mut rig = self.clone();
        for camera in &mut rig.cameras {
            let k = &mut camera.intrinsics;
            let size = |n: u32| ((f64::from(n) * scale).round() as u32).max(1);
            let (width, height) = (size(k.width), size(k.height));
            let (sx, sy) = (f64::from(width) / f64::from(k.width), f64::from(height) / f64::from(k.height));
            // Pixel centres are at integers: the image edge −0.5 stays at −0.5.
            *k = Intrinsics { fx: k.fx * sx, fy: k.fy * sy, cx: (k.cx + 0.5) * sx - 0.5, cy: (k.cy + 0.5) * sy - 0.5, width, height };
        }
        Ok(rig)
    }

    /// The camera's pose in the world for a given head pose (ignored by static rigs).
    ///
    /// Invert it (`.inverse()`) for `camera_from_world`, which takes world points into the
    /// camera frame that [`project`] expects; compute it once per frame and camera.
    pub fn world_from_camera(&self, camera: &Camera, world_from_head: &Isometry3<f64>) -> Isometry3<f64> {
        match self.mounting {
            Mounting::HeadMounted => world_from_head * camera.rig_from_camera,
            Mounting::Static => camera.rig_from_camera,
        }
    }
}

/// Why a rig or camera description is not valid. File-independent; [`file::RigFileError`] adds
/// the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidRig {
    /// The rig's name is empty or only whitespace.
    #[error("the rig name is empty")]
    EmptyName,
    /// The rig lists no cameras.
    #[error("rig `{rig}` has no cameras; add at least one [[cameras]] entry")]
    NoCameras {
        /// The rig's name.
        rig: String,
    },
    /// Two cameras of the rig have the same name.
    #[error("camera name `{name}` is used by cameras {first} and {second}; camera names must be unique")]
    DuplicateCamera {
        /// The repeated name.
        name: String,
        /// The index (from 0, in file order) of the first camera with the name.
        first: usize,
        /// The index of the later camera that repeats it.
        second: usize,
    },
    /// A field of a camera is unusable (a bad name, an unknown model, a value that is not finite
    /// or out of range, a rotation that is not one); also a bad `scale` given to [`Rig::scaled`],
    /// reported for camera `*`.
    #[error("camera `{camera}`: field `{field}`: {problem}")]
    Field {
        /// The camera's name, or `#index` when the name itself is the problem.
        camera: String,
        /// The field's path in the rig file, e.g. `intrinsics.fx`.
        field: &'static str,
        /// What is wrong: the value found and what was expected.
        problem: String,
    },
}

/// Largest accepted deviation of `RᵀR` from the identity (per entry) for a rotation read from
/// a file. Loose enough that matrices written with four decimals load; the matrix is then
/// replaced by the nearest rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

impl CameraSpec {
    /// Checks every field and builds the camera. `index` is the camera's position in its rig,
    /// used to name it in errors when its name is unusable.
    pub fn validate(self, index: usize) -> Result<Camera, InvalidRig> {
        let name_ok = !self.name.is_empty() && self.name.len() <= 64 && self.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !name_ok {
            return Err(InvalidRig::Field {
                camera: format!("#{index}"),
                field: "name",
                problem: format!("`{}` is not a usable camera name; expected 1 to 64 characters from A-Z, a-z, 0-9, `_` and `-`", self.name),
            });
        }
        let camera = self.name;
        let err = |field: &'static str, problem: String| InvalidRig::Field { camera: camera.clone(), field, problem };

        let kind: CameraModelKind = self.model.parse().map_err(|problem| err("model", problem))?;

        let i = &self.intrinsics;
        for (field, value) in [("intrinsics.fx", i.fx), ("intrinsics.fy", i.fy), ("intrinsics.cx", i.cx), ("intrinsics.cy", i.cy)] {
            if !value.is_finite() {
                return Err(err(field, format!("must be a finite number, got {value}")));
            }
        }
        for (field, value) in [("intrinsics.fx", i.fx), ("intrinsics.fy", i.fy)] {
            if value <= 0.0 {
                return Err(err(field, format!("focal length must be > 0 pixels, got {value}")));
            }
        }
        for (field, value) in [("intrinsics.width", i.width), ("intrinsics.height", i.height)] {
            if value == 0 {
                return Err(err(field, "image size must be at least 1 pixel, got 0".to_string()));
            }
        }
        for (field, value, size) in [("intrinsics.cx", i.cx, i.width), ("intrinsics.cy", i.cy, i.height)] {
            let max = f64::from(size) - 0.5;
            if !(-0.5..=max).contains(&value) {
                return Err(err(
                    field,
                    format!("principal point {value} lies outside the image; expected a value in [-0.5, {max}] (pixel centres are at integers)"),
                ));
            }
        }
        let model = match (kind, i.fov_max_deg) {
            (CameraModelKind::Pinhole, None) => CameraModel::Pinhole,
            (CameraModelKind::Pinhole, Some(v)) => {
                return Err(err(
                    "intrinsics.fov_max_deg",
                    format!("is only meaningful for model `fisheye_equidistant`; remove it for a pinhole camera (got {v})"),
                ))
            }
            (CameraModelKind::FisheyeEquidistant, None) => {
                return Err(err(
                    "intrinsics.fov_max_deg",
                    "is required for model `fisheye_equidistant`: the full opening angle of the image circle in degrees".to_string(),
                ))
            }
            (CameraModelKind::FisheyeEquidistant, Some(v)) => {
                if !v.is_finite() || v <= 0.0 || v > 360.0 {
                    return Err(err("intrinsics.fov_max_deg", format!("must be in (0, 360] degrees, got {v}")));
                }
                CameraModel::FisheyeEquidistant { fov_max_deg: v }
            }
        };

        let rig_from_camera = validate_pose(&self.rig_from_camera).map_err(|(field, problem)| err(field, problem))?;

        Ok(Camera {
            name: camera,
            model,
            intrinsics: Intrinsics { fx: i.fx, fy: i.fy, cx: i.cx, cy: i.cy, width: i.width, height: i.height },
            rig_from_camera,
        })
    }
}

/// Checks a pose read from a file and snaps its rotation to the nearest rotation matrix.
fn validate_pose(pose: &PoseSpec) -> Result<Isometry3<f64>, (&'static str, String)> {
    let r = &pose.rotation;
    if let Some(v) = r.iter().flatten().find(|v| !v.is_finite()) {
        return Err(("rig_from_camera.rotation", format!("must contain finite numbers, got {v}")));
    }
    if let Some(v) = pose.translation.iter().find(|v| !v.is_finite()) {
        return Err(("rig_from_camera.translation", format!("must contain finite numbers, got {v}")));
    }
    let m = Matrix3::from_fn(|row, col| r[row][col]);
    let deviation = (m.transpose() * m - Matrix3::identity()).abs().max();
    if deviation > ROTATION_TOLERANCE {
        return Err((
            "rig_from_camera.rotation",
            format!(
                "is not orthonormal: RᵀR differs from the identity by up to {deviation:.3e} (allowed {ROTATION_TOLERANCE:e}); \
                 expected the 3×3 rotation whose columns are the camera's x, y, z axes in the rig frame"
            ),
        ));
    }
    let det = m.determinant();
    if det <= 0.0 {
        return Err((
            "rig_from_camera.rotation",
            format!("is a reflection (determinant {det:.4}), not a rotation; the camera axes must be right-handed"),
        ));
    }
    // Nearest rotation in the Frobenius norm: U·Vᵀ from the SVD (polar decomposition).
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u.expect("SVD computed with U"), svd.v_t.expect("SVD computed with Vᵀ"));
    let rotation = Rotation3::from_matrix_unchecked(u * v_t);
    let t = pose.translation;
    Ok(Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_rotation_matrix(&rotation)))
}

impl TryFrom<CameraSpec> for Camera {
    type Error = InvalidRig;

    fn try_from(spec: CameraSpec) -> Result<Self, Self::Error> {
        spec.validate(0)
    }
}

impl From<Camera> for CameraSpec {
    fn from(camera: Camera) -> Self {
        let i = camera.intrinsics;
        let fov_max_deg = match camera.model {
            CameraModel::Pinhole => None,
            CameraModel::FisheyeEquidistant { fov_max_deg } => Some(fov_max_deg),
        };
        // Rounded to 12 decimals (far below any physical meaning; rotations are re-snapped on
        // load) so that written files read cleanly: 1 instead of 0.9999999999999999, no -0.
        let tidy = |v: f64| (v * 1e12).round() / 1e12 + 0.0;
        let r = camera.rig_from_camera.rotation.to_rotation_matrix().into_inner().map(tidy);
        let t = camera.rig_from_camera.translation.vector.map(tidy);
        CameraSpec {
            name: camera.name,
            model: camera.model.name().to_string(),
            intrinsics: IntrinsicsSpec { fx: i.fx, fy: i.fy, cx: i.cx, cy: i.cy, width: i.width, height: i.height, fov_max_deg },
            rig_from_camera: PoseSpec { rotation: std::array::from_fn(|row| std::array::from_fn(|col| r[(row, col)])), translation: [t.x, t.y, t.z] },
        }
    }
}

impl RigSpec {
    /// Checks the rig and every camera and builds the rig.
    pub fn validate(self) -> Result<Rig, InvalidRig> {
        if self.name.trim().is_empty() {
            return Err(InvalidRig::EmptyName);
        }
        if self.cameras.is_empty() {
            return Err(InvalidRig::NoCameras { rig: self.name });
        }
        let cameras = self.cameras.into_iter().enumerate().map(|(index, spec)| spec.validate(index)).collect::<Result<Vec<_>, _>>()?;
        for (second, camera) in cameras.iter().enumerate() {
            if let Some(first) = cameras[..second].iter().position(|c| c.name == camera.name) {
                return Err(InvalidRig::DuplicateCamera { name: camera.name.clone(), first, second });
            }
        }
        Ok(Rig { name: self.name, mounting: self.mounting, cameras })
    }
}

impl TryFrom<RigSpec> for Rig {
    type Error = InvalidRig;

    fn try_from(spec: RigSpec) -> Result<Self, Self::Error> {
        spec.validate()
    }
}

impl From<Rig> for RigSpec {
    fn from(rig: Rig) -> Self {
        RigSpec { name: rig.name, mounting: rig.mounting, cameras: rig.cameras.into_iter().map(CameraSpec::from).collect() }
    }
}

/// The rotation (camera axes as columns, in the rig frame) of a camera looking along
/// `forward` with its image "down" (+y) as close to `down` as possible, i.e. without roll.
///
/// # Panics
/// If `forward` is zero or parallel to `down` (the roll is then undefined).
pub fn look_rotation(forward: Vector3<f64>, down: Vector3<f64>) -> Rotation3<f64> {
    let z = forward.normalize();
    let y = (down - z * down.dot(&z)).try_normalize(1e-9).expect("camera forward direction is parallel to `down`");
    let x = y.cross(&z);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]))
}

/// The closest candidate to `input` when it is close enough to be a plausible typo.
pub(crate) fn did_you_mean<'a>(input: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .into_iter()
        .map(|c| (strsim::jaro_winkler(input, c), c))
        .filter(|(score, _)| *score > 0.7)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}
