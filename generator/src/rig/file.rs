//! The rig file format (TOML or JSON) and its loader.
//!
//! The `*Spec` types are the file's shape, exactly as written; [`RigSpec::validate`] turns them
//! into a [`Rig`]. A rig file looks like this (`synthgen rigs show stereo-headset` prints a
//! complete one to start from):
//!
//! ```toml
//! name = "my-rig"
//! mounting = "head_mounted"        # or "static" (poses then are in the world frame)
//!
//! [[cameras]]
//! name = "left"                    # unique; A-Z a-z 0-9 _ -
//! model = "pinhole"                # or "fisheye_equidistant"
//!
//! [cameras.intrinsics]             # pixels; pixel centres at integer coordinates
//! fx = 260.0
//! fy = 260.0
//! cx = 319.5
//! cy = 239.5
//! width = 640
//! height = 480
//! # fov_max_deg = 150.0            # fisheye only: opening angle of the image circle
//!
//! [cameras.rig_from_camera]        # camera pose in the head (or world) frame
//! rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # rows; columns = camera axes
//! translation = [-0.04, 0.0, 0.0]  # camera centre, metres
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{InvalidRig, Mounting, Rig};

/// A rig as written in a rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSpec {
    pub name: String,
    pub mounting: Mounting,
    pub cameras: Vec<CameraSpec>,
}

/// A camera as written in a rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub name: String,
    /// `pinhole` or `fisheye_equidistant`; a string so that an unknown name is reported with
    /// its camera.
    pub model: String,
    pub intrinsics: IntrinsicsSpec,
    pub rig_from_camera: PoseSpec,
}

/// Intrinsics as written in a rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSpec {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
    /// Fisheye only: the full opening angle of the image circle in degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov_max_deg: Option<f64>,
}

/// A camera pose as written in a rig file: `p_rig = rotation · p_camera + translation`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Row-major 3×3 rotation; its columns are the camera's x (right), y (down) and z
    /// (forward) axes expressed in the rig frame.
    pub rotation: [[f64; 3]; 3],
    /// The camera centre in the rig frame, metres.
    pub translation: [f64; 3],
}

/// Why a rig file could not be used. Each variant names the file; the cause follows in the
/// error's source chain.
#[derive(Debug, thiserror::Error)]
pub enum RigFileError {
    #[error("cannot read rig file {}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("rig file {} must end in .toml or .json", path.display())]
    UnknownFormat { path: PathBuf },
    #[error("rig file {} is not a valid TOML rig description", path.display())]
    Toml {
        path: PathBuf,
        #[source]
        source: toml::de::Error,
    },
    #[error("rig file {} is not a valid JSON rig description", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("rig file {} describes an invalid rig", path.display())]
    Invalid {
        path: PathBuf,
        #[source]
        source: InvalidRig,
    },
}

/// The on-disk formats of a rig file, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigFormat {
    Toml,
    Json,
}

impl RigFormat {
    /// The format a path's extension names, if any.
    pub fn of_path(path: &Path) -> Option<RigFormat> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "toml" => Some(RigFormat::Toml),
            "json" => Some(RigFormat::Json),
            _ => None,
        }
    }
}

/// Reads and validates a rig file (`.toml` or `.json`).
pub fn load_rig_file(path: &Path) -> Result<Rig, RigFileError> {
    let format = RigFormat::of_path(path).ok_or_else(|| RigFileError::UnknownFormat { path: path.to_path_buf() })?;
    let text = std::fs::read_to_string(path).map_err(|source| RigFileError::Read { path: path.to_path_buf(), source })?;
    let spec: RigSpec = match format {
        RigFormat::Toml => toml::from_str(&text).map_err(|source| RigFileError::Toml { path: path.to_path_buf(), source })?,
        RigFormat::Json => serde_json::from_str(&text).map_err(|source| RigFileError::Json { path: path.to_path_buf(), source })?,
    };
    spec.validate().map_err(|source| RigFileError::Invalid { path: path.to_path_buf(), source })
}
