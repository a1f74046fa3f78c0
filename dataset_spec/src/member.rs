//! Member names: what follows the key's dot in a tar entry name (`s000123f0042.cam0.png`).
//!
//! The set is closed: a name the format does not define is an error, so a typo in the
//! generator cannot produce a dataset that silently lacks a member. WebDataset's decoders
//! pick a decoder by the last extension (`png`, `jpg`, `exr`, `npy`, `json`).

use std::cmp::Ordering;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind};

/// The encoding of a camera's RGB image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RgbFormat {
    /// Lossless 8-bit RGB PNG (`camN.png`).
    Png,
    /// Baseline 8-bit RGB JPEG (`camN.jpg`).
    Jpeg,
}

impl RgbFormat {
    /// Every format, in the order tools list them.
    pub const ALL: [RgbFormat; 2] = [RgbFormat::Png, RgbFormat::Jpeg];

    /// The format's name, as serialised (`png`, `jpeg`) and as flags take it.
    pub fn name(self) -> &'static str {
        match self {
            RgbFormat::Png => "png",
            RgbFormat::Jpeg => "jpeg",
        }
    }

    /// The file extension the member name ends with.
    pub fn extension(self) -> &'static str {
        match self {
            RgbFormat::Png => "png",
            RgbFormat::Jpeg => "jpg",
        }
    }
}

/// One member of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Member {
    /// `camN.png` / `camN.jpg`: the RGB image of camera `N`.
    Rgb {
        /// The camera index `N`, as numbered in the rig (written in decimal without leading zeros).
        camera: u8,
        /// PNG or JPEG; one dataset uses the same for every camera.
        format: RgbFormat,
    },
    /// `camN.depth.exr`: float32 depth in metres along camera `N`'s z axis.
    Depth {
        /// The camera index `N`, as numbered in the rig.
        camera: u8,
    },
    /// `camN.mask.png`: 8-bit instance mask of camera `N` (0 background, 1 left and 2 right
    /// hand, 3 left and 4 right arm).
    Mask {
        /// The camera index `N`, as numbered in the rig.
        camera: u8,
    },
    /// `verts.npy`: float32 `[2, 4023, 3]` posed vertices of both hands.
    Verts,
    /// `joints.npy`: float32 `[2, 21, 3]` keypoints of both hands.
    Joints,
    /// `json`: every other label of the frame, one JSON object.
    Labels,
}

impl Member {
    /// The member name as it appears after the key and its dot.
    pub fn name(&self) -> String {
        match self {
            Member::Rgb { camera, format } => format!("cam{camera}.{}", format.extension()),
            Member::Depth { camera } => format!("cam{camera}.depth.exr"),
            Member::Mask { camera } => format!("cam{camera}.mask.png"),
            Member::Verts => "verts.npy".to_owned(),
            Member::Joints => "joints.npy".to_owned(),
            Member::Labels => "json".to_owned(),
        }
    }

    /// The camera this member belongs to, for per-camera members.
    pub fn camera(&self) -> Option<u8> {
        match self {
            Member::Rgb { camera, .. } | Member::Depth { camera } | Member::Mask { camera } => Some(*camera),
            Member::Verts | Member::Joints | Member::Labels => None,
        }
    }

    /// Every member a full sample of a rig with `cameras` cameras has: per camera RGB in
    /// `format`, depth and mask; then verts, joints and labels. Sorted by name.
    pub fn full_set(cameras: u8, format: RgbFormat) -> Vec<Member> {
        let mut members: Vec<Member> = (0..cameras)
            .flat_map(|camera| [Member::Rgb { camera, format }, Member::Depth { camera }, Member::Mask { camera }])
            .chain([Member::Verts, Member::Joints, Member::Labels])
            .collect();
        members.sort();
        members
    }
}

fn bad_name(name: &str, reason: impl Into<String>) -> Error {
    ErrorKind::BadMemberName { name: name.to_owned(), reason: reason.into() }.into()
}

impl FromStr for RgbFormat {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        RgbFormat::ALL.into_iter().find(|f| f.name() == text).ok_or_else(|| format!("unknown RGB format {text:?}: expected png or jpeg"))
    }
}

impl FromStr for Member {
    type Err = Error;

    fn from_str(name: &str) -> Result<Self, Error> {
        match name {
            "verts.npy" => return Ok(Member::Verts),
            "joints.npy" => return Ok(Member::Joints),
            "json" => return Ok(Member::Labels),
            _ => {}
        }
        let rest = name
            .strip_prefix("cam")
            .ok_or_else(|| bad_name(name, "expected camN.png, camN.jpg, camN.depth.exr, camN.mask.png, verts.npy, joints.npy or json"))?;
        let (number, kind) = rest.split_once('.').ok_or_else(|| bad_name(name, "no extension after the camera number"))?;
        let valid_number = !number.is_empty() && number.bytes().all(|b| b.is_ascii_digit()) && (number == "0" || !number.starts_with('0'));
        let camera: u8 = valid_number
            .then(|| number.parse().ok())
            .flatten()
            .ok_or_else(|| bad_name(name, "camera number must be 0..=255 in decimal without leading zeros"))?;
        match kind {
            "png" => Ok(Member::Rgb { camera, format: RgbFormat::Png }),
            "jpg" => Ok(Member::Rgb { camera, format: RgbFormat::Jpeg }),
            "depth.exr" => Ok(Member::Depth { camera }),
            "mask.png" => Ok(Member::Mask { camera }),
            _ => Err(bad_name(name, "a camera member must end in .png, .jpg, .depth.exr or .mask.png")),
        }
    }
}

impl fmt::Display for Member {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// Members sort by their names, the order in which a shard stores them.
impl Ord for Member {
    fn cmp(&self, other: &Self) -> Ordering {
        self.name().cmp(&other.name())
    }
}

impl PartialOrd for Member {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// In JSON (`dataset.json`'s member list) a member is its name.
impl Serialize for Member {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.name())
    }
}

impl<'de> Deserialize<'de> for Member {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for member in Member::full_set(3, RgbFormat::Jpeg).into_iter().chain(Member::full_set(1, RgbFormat::Png)) {
            assert_eq!(member.name().parse::<Member>().unwrap(), member);
        }
        assert_eq!(Member::Depth { camera: 12 }.name(), "cam12.depth.exr");
    }

    #[test]
    fn unknown_names_are_rejected() {
        for name in ["cam.png", "cam01.png", "cam0.tif", "cam256.png", "cam0", "verts", "cam0.depth.png", "camx.png", "npy"] {
            assert!(name.parse::<Member>().is_err(), "{name} was accepted");
        }
    }

    #[test]
    fn full_set_is_sorted_by_name() {
        let names: Vec<String> = Member::full_set(2, RgbFormat::Png).iter().map(Member::name).collect();
        assert_eq!(
            names,
            ["cam0.depth.exr", "cam0.mask.png", "cam0.png", "cam1.depth.exr", "cam1.mask.png", "cam1.png", "joints.npy", "json", "verts.npy"]
        );
    }
}
