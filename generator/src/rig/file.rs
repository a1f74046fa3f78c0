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
    /// The rig's name, recorded with the dataset; must not be blank.
    pub name: String,
    /// What the cameras are fixed to, and so which frame their poses are in.
    pub mounting: Mounting,
    /// The cameras in view order (the order of every label and image); at least one.
    pub cameras: Vec<CameraSpec>,
}

/// A camera as written in a rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Unique within the rig and used in file names: 1 to 64 characters from `[A-Za-z0-9_-]`.
    pub name: String,
    /// `pinhole` or `fisheye_equidistant`; a string so that an unknown name is reported with
    /// its camera.
    pub model: String,
    /// Focal lengths, principal point and image size, in pixels.
    pub intrinsics: IntrinsicsSpec,
    /// The camera's pose in the rig frame (the head frame, or the world frame for static rigs).
    pub rig_from_camera: PoseSpec,
}

/// Intrinsics as written in a rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSpec {
    /// Horizontal focal length in pixels; > 0.
    pub fx: f64,
    /// Vertical focal length in pixels; > 0.
    pub fy: f64,
    /// Principal point, horizontal, in OpenCV pixels (pixel centres at integers), in
    /// `[-0.5, width - 0.5]`.
    pub cx: f64,
    /// Principal point, vertical, in OpenCV pixels, in `[-0.5, height - 0.5]`.
    pub cy: f64,
    /// Image width in pixels; at least 1.
    pub width: u32,
    /// Image height in pixels; at least 1.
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
    /// The file does not exist or cannot be read as UTF-8 text.
    #[error("cannot read rig file {}", path.display())]
    Read {
        /// The rig file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file's extension is neither `.toml` nor `.json`.
    #[error("rig file {} must end in .toml or .json", path.display())]
    UnknownFormat {
        /// The rig file.
        path: PathBuf,
    },
    /// The TOML does not parse, or does not have the shape of a [`RigSpec`] (a missing or
    /// unknown key, a wrong type).
    #[error("rig file {} is not a valid TOML rig description", path.display())]
    Toml {
        /// The rig file.
        path: PathBuf,
        /// The parser's error, with its line and column.
        #[source]
        source: toml::de::Error,
    },
    /// The JSON does not parse, or does not have the shape of a [`RigSpec`].
    #[error("rig file {} is not a valid JSON rig description", path.display())]
    Json {
        /// The rig file.
        path: PathBuf,
        /// The parser's error, with its line and column.
        #[source]
        source: serde_json::Error,
    },
    /// The file has the right shape but its values fail validation ([`RigSpec::validate`]).
    #[error("rig file {} describes an invalid rig", path.display())]
    Invalid {
        /// The rig file.
        path: PathBuf,
        /// What is wrong, naming the camera and field.
        #[source]
        source: InvalidRig,
    },
}

/// The on-disk formats of a rig file, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigFormat {
    /// `.toml`, the format `synthgen rigs show` prints by default.
    Toml,
    /// `.json`.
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
