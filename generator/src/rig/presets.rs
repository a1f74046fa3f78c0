//! The built-in rigs and the lookup of a rig by preset name or file.
//!
//! All head-mounted poses are in the head frame (x right, y down, z forward, origin at the
//! centre of the headset's front plate at eye height). Angles below: *pitch* tilts the
//! optical axis down, *yaw* turns it outward (away from the nose).
//!
//! - **`stereo-headset`** (default): the paper's "two egocentric views to simulate a
//!   customised camera headset". Two pinhole cameras 8 cm apart (±4 cm, about the human
//!   interpupillary distance, so the views overlap almost fully over the hands), parallel and
//!   pitched 20° down, because hands at work sit 20–40 cm below eye level at 20–70 cm.
//!   640×480 with fx = fy = 260 px: about 102° × 85°, wide enough that both hands and
//!   forearms stay in view while they move; the principal point is the image centre.
//! - **`quad-headset`**: four equidistant-fisheye tracking cameras in the layout of common
//!   inside-out VR headsets: two on the front corners (±5 cm, yaw 10° outward, pitch 15°
//!   down) and two at the sides (±9 cm, 3 cm back, yaw 60° outward, pitch 35° down), 640×640
//!   with a 150° image circle inscribed in the image (what Cycles' fisheye renders).
//! - **`studio-18`**: 18 static cameras like the paper's capture studio of 18 synchronised
//!   Z-Cams: 17 on rings around the hand workspace (centre 25 cm below the eyes and 40 cm in
//!   front of them), 0.7–0.9 m from it, above, in front, beside and below the hands, all
//!   looking at the workspace centre; `cam18` is the one egocentric view, on the forehead
//!   (as in the paper, where the last three views — the evaluation group — include the only
//!   egocentric one). 800×600 pinhole, fx = fy = 700 px (about 60° × 46°; the closer
//!   egocentric `cam18` has fx = fy = 450 px, about 83° × 67°). Static cameras are
//!   placed in the world frame, taken to be the head frame at rest (the head's pose at the
//!   origin with identity rotation).

use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::file::{load_rig_file, RigFileError, RigFormat};
use super::{did_you_mean, look_rotation, Camera, CameraModel, Intrinsics, Mounting, Rig};

/// The preset used when no rig is named.
pub const DEFAULT_PRESET: &str = "stereo-headset";

/// A built-in rig.
pub struct Preset {
    /// The name that selects it on the command line, e.g. `stereo-headset`; also the rig's name.
    pub name: &'static str,
    /// One line for `synthgen rigs list`.
    pub description: &'static str,
    build: fn() -> Rig,
}

impl Preset {
    /// Builds the preset's rig.
    pub fn rig(&self) -> Rig {
        (self.build)()
    }
}

/// All presets, default first.
pub fn presets() -> &'static [Preset] {
    &PRESETS
}

static PRESETS: [Preset; 3] = [
    Preset {
        name: "stereo-headset",
        description: "two forward, 20° down-looking pinhole cameras 8 cm apart on a headset (the paper's egocentric pair)",
        build: stereo_headset,
    },
    Preset {
        name: "quad-headset",
        description: "four 150° fisheye cameras like inside-out VR headsets: two front, two side/down",
        build: quad_headset,
    },
    Preset {
        name: "studio-18",
        description: "18 static cameras around the hand workspace at 0.5-0.9 m, like the paper's capture studio",
        build: studio_18,
    },
];

/// Why a rig named on the command line could not be found or loaded.
#[derive(Debug, thiserror::Error)]
pub enum RigLookupError {
    /// The argument is neither a preset name nor a rig file (no `.toml`/`.json` extension, no
    /// such path).
    #[error("unknown rig preset `{name}`{}; presets: {}, or give a .toml/.json rig file",
        suggestion.map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default(),
        PRESETS.iter().map(|p| p.name).collect::<Vec<_>>().join(", "))]
    UnknownPreset {
        /// The name as given on the command line.
        name: String,
        /// The preset name closest to it, when it looks like a typo of one.
        suggestion: Option<&'static str>,
    },
    /// The argument names a rig file that cannot be read or is not a valid rig.
    #[error(transparent)]
    File(#[from] RigFileError),
}

/// The preset with this name.
pub fn preset(name: &str) -> Result<Rig, RigLookupError> {
    match PRESETS.iter().find(|p| p.name == name) {
        Some(p) => Ok(p.rig()),
        None => Err(RigLookupError::UnknownPreset { name: name.to_string(), suggestion: did_you_mean(name, PRESETS.iter().map(|p| p.name)) }),
    }
}

/// A rig from a command-line argument: a preset name, or the path of a `.toml`/`.json` rig
/// file (anything with such an extension, or that exists, is read as a file).
pub fn resolve(name_or_path: &str) -> Result<Rig, RigLookupError> {
    if PRESETS.iter().any(|p| p.name == name_or_path) {
        return preset(name_or_path);
    }
    let path = Path::new(name_or_path);
    if RigFormat::of_path(path).is_some() || path.exists() {
        return Ok(load_rig_file(path)?);
    }
    preset(name_or_path)
}

/// A camera of a preset; presets are fixed data, so their validity is proven by tests rather
/// than checked at run time.
fn camera(name: &str, model: CameraModel, intrinsics: Intrinsics, position: [f64; 3], forward: Vector3<f64>) -> Camera {
    let rotation = look_rotation(forward, Vector3::y());
    Camera {
        name: name.to_string(),
        model,
        intrinsics,
        rig_from_camera: Isometry3::from_parts(
            Translation3::new(position[0], position[1], position[2]),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ),
    }
}

/// The optical axis of a camera yawed outward by `yaw_deg` (towards +x for `side = 1`, −x for
/// `side = -1`) and pitched down by `pitch_deg`, in the head frame.
fn direction(side: f64, yaw_deg: f64, pitch_deg: f64) -> Vector3<f64> {
    let (yaw, pitch) = (yaw_deg.to_radians(), pitch_deg.to_radians());
    Vector3::new(side * yaw.sin() * pitch.cos(), pitch.sin(), yaw.cos() * pitch.cos())
}

fn stereo_headset() -> Rig {
    let k = Intrinsics::centred(640, 480, 260.0, 260.0);
    Rig {
        name: "stereo-headset".into(),
        mounting: Mounting::HeadMounted,
        cameras: vec![
            camera("left", CameraModel::Pinhole, k, [-0.04, 0.0, 0.0], direction(-1.0, 0.0, 20.0)),
            camera("right", CameraModel::Pinhole, k, [0.04, 0.0, 0.0], direction(1.0, 0.0, 20.0)),
        ],
    }
}

fn quad_headset() -> Rig {
    let fov_max_deg = 150.0;
    // Cycles' equidistant fisheye inscribes the image circle: fov · f = image size.
    let f = 640.0 / f64::to_radians(fov_max_deg);
    let k = Intrinsics::centred(640, 640, f, f);
    let model = CameraModel::FisheyeEquidistant { fov_max_deg };
    Rig {
        name: "quad-headset".into(),
        mounting: Mounting::HeadMounted,
        cameras: vec![
            camera("front-left", model, k, [-0.05, -0.01, 0.0], direction(-1.0, 10.0, 15.0)),
            camera("front-right", model, k, [0.05, -0.01, 0.0], direction(1.0, 10.0, 15.0)),
            camera("side-left", model, k, [-0.09, 0.02, -0.03], direction(-1.0, 60.0, 35.0)),
            camera("side-right", model, k, [0.09, 0.02, -0.03], direction(1.0, 60.0, 35.0)),
        ],
    }
}

/// Centre of the hand workspace that the studio cameras look at, in the head frame at rest.
pub const STUDIO_WORKSPACE_CENTRE: [f64; 3] = [0.0, 0.25, 0.4];

fn studio_18() -> Rig {
    let k = Intrinsics::centred(800, 600, 700.0, 700.0);
    let centre = Point3::from(STUDIO_WORKSPACE_CENTRE);
    // (elevation above the workspace centre, distance, azimuths; 0° = straight in front of
    // the person, positive towards their right).
    let rings: [(f64, f64, &[f64]); 5] = [
        (50.0, 0.8, &[-60.0, -20.0, 20.0, 60.0]),
        (20.0, 0.9, &[-90.0, -54.0, -18.0, 18.0, 54.0, 90.0]),
        (-15.0, 0.75, &[-60.0, -20.0, 20.0, 60.0]),
        (75.0, 0.7, &[0.0]),
        (30.0, 0.9, &[-120.0, 120.0]),
    ];
    let mut cameras = Vec::with_capacity(18);
    for (elevation_deg, distance, azimuths) in rings {
        for azimuth_deg in azimuths {
            let (el, az) = (elevation_deg.to_radians(), azimuth_deg.to_radians());
            let offset = distance * Vector3::new(az.sin() * el.cos(), -el.sin(), az.cos() * el.cos());
            let position = centre + offset;
            let name = format!("cam{:02}", cameras.len() + 1);
            cameras.push(camera(&name, CameraModel::Pinhole, k, position.into(), -offset));
        }
    }
    // The egocentric view is closer (0.5 m), so it has a wider lens to frame the same hands.
    let ego = Point3::new(0.0, -0.08, 0.02);
    let ego_k = Intrinsics::centred(800, 600, 450.0, 450.0);
    cameras.push(camera("cam18", CameraModel::Pinhole, ego_k, ego.into(), centre - ego));
    Rig { name: "studio-18".into(), mounting: Mounting::Static, cameras }
}
