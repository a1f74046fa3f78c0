//! Which bone of a hand file plays which part: joint names of rigs not made by MakeHuman.
//!
//! A *role* is what a bone stands for: one of the 21 keypoints of [`KEYPOINT_NAMES`] (the
//! bone whose head is that keypoint; for a fingertip, a tip joint whose head is the tip),
//! or one of the bones beyond them that the motion code moves ([`EXTRA_ROLES`]: forearm
//! and metacarpals). The bone that [`super::keypoint_bone`] names for a fingertip, the
//! one whose far end the tip vertex caps, is the bone of the joint before the tip (the
//! DIP, or the thumb's IP), so it needs no role of its own.
//!
//! A naming convention is data: a [`Scheme`] is a table of role → bone name, and
//! [`SCHEMES`] holds MakeHuman, W3C WebXR Hand Input, Mixamo, Blender Rigify (metarig)
//! and MANO / SMPL-X. A [`JointMap`] is a table of the same shape read from a TOML file
//! (`assets inspect --joint-map`), for any other rig. Both are matched against a file's
//! bones by one rule, [`normalise`]: a `namespace:` (Mixamo's `mixamorig:`), a side
//! suffix or prefix (`.L`, `_r`, `Left…`, `right_`) and case are ignored, and so are the
//! separators `-`, `_`, `.` and spaces. One table therefore serves both hands.
//!
//! [`detect`] gives the first scheme that maps all 21 keypoints, as a [`JointMapping`]
//! (role → bone index). A fingertip is the head of its tip joint where the rig has one
//! (WebXR's `*-tip`, Mixamo's `…4`), and otherwise the skin vertex farthest along the
//! finger's last bone, as for the baked MakeHuman hands (`bake::keypoints`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use handmesh::TriMesh;

use super::{is_fingertip, AssetError, HandSide, Keypoint, Skeleton, SkinInfluences, KEYPOINT_NAMES};

/// The roles beyond the keypoints: the bones that posing moves but no keypoint sits on.
pub const EXTRA_ROLES: [&str; 6] = ["forearm", "forearm_twist", "index_metacarpal", "middle_metacarpal", "ring_metacarpal", "little_metacarpal"];

/// How many roles there are: the 21 keypoints, then [`EXTRA_ROLES`].
pub const ROLE_COUNT: usize = 21 + EXTRA_ROLES.len();

/// The name of role `r` (a keypoint name for `r < 21`), as joint maps spell it.
pub fn role_name(r: usize) -> &'static str {
    if r < 21 {
        KEYPOINT_NAMES[r]
    } else {
        EXTRA_ROLES[r - 21]
    }
}

/// The role a joint map key names.
pub fn role_index(name: &str) -> Option<usize> {
    (0..ROLE_COUNT).find(|&r| role_name(r) == name)
}

/// Whether a joint map must name a bone for role `r`: every keypoint but the fingertips.
fn required(r: usize) -> bool {
    r < 21 && !is_fingertip(r)
}

/// One naming convention of hand rigs, as a table.
#[derive(Debug, PartialEq, Eq)]
pub struct Scheme {
    /// The short name that `inspect` reports, e.g. `webxr`.
    pub id: &'static str,
    /// What the scheme is, for people.
    pub title: &'static str,
    /// Role → bone name, as the right hand spells it where the side is part of the name:
    /// `{Side}` stands for `Right`/`Left`, `{side}` for `right`/`left`, `{S}` for `R`/`L`.
    /// Roles a scheme has no bone for are absent.
    pub bones: &'static [(&'static str, &'static str)],
}

impl Scheme {
    /// The bone name this scheme gives role `r` on `side`, if it has one.
    pub fn bone(&self, r: usize, side: HandSide) -> Option<String> {
        let role = role_name(r);
        self.bones.iter().find(|(k, _)| *k == role).map(|(_, name)| spell(name, side))
    }
}

/// Fills a [`Scheme`] name's side placeholders in.
fn spell(template: &str, side: HandSide) -> String {
    let (long, lower, short) = match side {
        HandSide::Left => ("Left", "left", "L"),
        HandSide::Right => ("Right", "right", "R"),
    };
    template.replace("{Side}", long).replace("{side}", lower).replace("{S}", short)
}

/// MakeHuman's default rig, as the baked hands have it ([`super::BONE_NAMES`]).
pub const MAKEHUMAN: Scheme = Scheme {
    id: "makehuman",
    title: "MakeHuman default rig",
    bones: &[
        ("wrist", "wrist"),
        ("thumb_cmc", "finger1-1"),
        ("thumb_mcp", "finger1-2"),
        ("thumb_ip", "finger1-3"),
        ("index_mcp", "finger2-1"),
        ("index_pip", "finger2-2"),
        ("index_dip", "finger2-3"),
        ("middle_mcp", "finger3-1"),
        ("middle_pip", "finger3-2"),
        ("middle_dip", "finger3-3"),
        ("ring_mcp", "finger4-1"),
        ("ring_pip", "finger4-2"),
        ("ring_dip", "finger4-3"),
        ("little_mcp", "finger5-1"),
        ("little_pip", "finger5-2"),
        ("little_dip", "finger5-3"),
        ("forearm", "lowerarm01"),
        ("forearm_twist", "lowerarm02"),
        ("index_metacarpal", "metacarpal1"),
        ("middle_metacarpal", "metacarpal2"),
        ("ring_metacarpal", "metacarpal3"),
        ("little_metacarpal", "metacarpal4"),
    ],
};

/// The 25 joints of the W3C WebXR Hand Input Module (`XRHandJoint`), tips included.
pub const WEBXR: Scheme = Scheme {
    id: "webxr",
    title: "W3C WebXR Hand Input",
    bones: &[
        ("wrist", "wrist"),
        ("thumb_cmc", "thumb-metacarpal"),
        ("thumb_mcp", "thumb-phalanx-proximal"),
        ("thumb_ip", "thumb-phalanx-distal"),
        ("thumb_tip", "thumb-tip"),
        ("index_mcp", "index-finger-phalanx-proximal"),
        ("index_pip", "index-finger-phalanx-intermediate"),
        ("index_dip", "index-finger-phalanx-distal"),
        ("index_tip", "index-finger-tip"),
        ("middle_mcp", "middle-finger-phalanx-proximal"),
        ("middle_pip", "middle-finger-phalanx-intermediate"),
        ("middle_dip", "middle-finger-phalanx-distal"),
        ("middle_tip", "middle-finger-tip"),
        ("ring_mcp", "ring-finger-phalanx-proximal"),
        ("ring_pip", "ring-finger-phalanx-intermediate"),
        ("ring_dip", "ring-finger-phalanx-distal"),
        ("ring_tip", "ring-finger-tip"),
        ("little_mcp", "pinky-finger-phalanx-proximal"),
        ("little_pip", "pinky-finger-phalanx-intermediate"),
        ("little_dip", "pinky-finger-phalanx-distal"),
        ("little_tip", "pinky-finger-tip"),
        ("index_metacarpal", "index-finger-metacarpal"),
        ("middle_metacarpal", "middle-finger-metacarpal"),
        ("ring_metacarpal", "ring-finger-metacarpal"),
        ("little_metacarpal", "pinky-finger-metacarpal"),
    ],
};

/// Mixamo's rig: no metacarpals, and `…4` is the end joint at each fingertip.
pub const MIXAMO: Scheme = Scheme {
    id: "mixamo",
    title: "Mixamo",
    bones: &[
        ("wrist", "mixamorig:{Side}Hand"),
        ("thumb_cmc", "mixamorig:{Side}HandThumb1"),
        ("thumb_mcp", "mixamorig:{Side}HandThumb2"),
        ("thumb_ip", "mixamorig:{Side}HandThumb3"),
        ("thumb_tip", "mixamorig:{Side}HandThumb4"),
        ("index_mcp", "mixamorig:{Side}HandIndex1"),
        ("index_pip", "mixamorig:{Side}HandIndex2"),
        ("index_dip", "mixamorig:{Side}HandIndex3"),
        ("index_tip", "mixamorig:{Side}HandIndex4"),
        ("middle_mcp", "mixamorig:{Side}HandMiddle1"),
        ("middle_pip", "mixamorig:{Side}HandMiddle2"),
        ("middle_dip", "mixamorig:{Side}HandMiddle3"),
        ("middle_tip", "mixamorig:{Side}HandMiddle4"),
        ("ring_mcp", "mixamorig:{Side}HandRing1"),
        ("ring_pip", "mixamorig:{Side}HandRing2"),
        ("ring_dip", "mixamorig:{Side}HandRing3"),
        ("ring_tip", "mixamorig:{Side}HandRing4"),
        ("little_mcp", "mixamorig:{Side}HandPinky1"),
        ("little_pip", "mixamorig:{Side}HandPinky2"),
        ("little_dip", "mixamorig:{Side}HandPinky3"),
        ("little_tip", "mixamorig:{Side}HandPinky4"),
        ("forearm", "mixamorig:{Side}ForeArm"),
    ],
};

/// Blender's Rigify human metarig: `thumb.01` is the thumb metacarpal, `palm.01`–`palm.04`
/// the others; no tip bones.
pub const RIGIFY: Scheme = Scheme {
    id: "rigify",
    title: "Blender Rigify / metarig",
    bones: &[
        ("wrist", "hand.{S}"),
        ("thumb_cmc", "thumb.01.{S}"),
        ("thumb_mcp", "thumb.02.{S}"),
        ("thumb_ip", "thumb.03.{S}"),
        ("index_mcp", "f_index.01.{S}"),
        ("index_pip", "f_index.02.{S}"),
        ("index_dip", "f_index.03.{S}"),
        ("middle_mcp", "f_middle.01.{S}"),
        ("middle_pip", "f_middle.02.{S}"),
        ("middle_dip", "f_middle.03.{S}"),
        ("ring_mcp", "f_ring.01.{S}"),
        ("ring_pip", "f_ring.02.{S}"),
        ("ring_dip", "f_ring.03.{S}"),
        ("little_mcp", "f_pinky.01.{S}"),
        ("little_pip", "f_pinky.02.{S}"),
        ("little_dip", "f_pinky.03.{S}"),
        ("forearm", "forearm.{S}"),
        ("index_metacarpal", "palm.01.{S}"),
        ("middle_metacarpal", "palm.02.{S}"),
        ("ring_metacarpal", "palm.03.{S}"),
        ("little_metacarpal", "palm.04.{S}"),
    ],
};

/// MANO's 16 joints as SMPL-X names them (`right_index1` …); MANO's tips are vertices.
pub const MANO: Scheme = Scheme {
    id: "mano",
    title: "MANO / SMPL-X",
    bones: &[
        ("wrist", "{side}_wrist"),
        ("thumb_cmc", "{side}_thumb1"),
        ("thumb_mcp", "{side}_thumb2"),
        ("thumb_ip", "{side}_thumb3"),
        ("index_mcp", "{side}_index1"),
        ("index_pip", "{side}_index2"),
        ("index_dip", "{side}_index3"),
        ("middle_mcp", "{side}_middle1"),
        ("middle_pip", "{side}_middle2"),
        ("middle_dip", "{side}_middle3"),
        ("ring_mcp", "{side}_ring1"),
        ("ring_pip", "{side}_ring2"),
        ("ring_dip", "{side}_ring3"),
        ("little_mcp", "{side}_pinky1"),
        ("little_pip", "{side}_pinky2"),
        ("little_dip", "{side}_pinky3"),
        ("forearm", "{side}_elbow"),
    ],
};

/// The built-in schemes, in the order [`detect`] tries them.
pub const SCHEMES: [&Scheme; 5] = [&MAKEHUMAN, &WEBXR, &MIXAMO, &RIGIFY, &MANO];

/// A bone name as every table is compared: without a `namespace:` (or Mixamo's
/// `mixamorig_`), without a side suffix or prefix, lower case, without separators
/// (`-`, `_`, `.`, space); with the side it named, if it named one.
///
/// `mixamorig:RightHandIndex1` → `handindex1` (right), `f_index.01.L` → `findex01`
/// (left), `index-finger-tip` → `indexfingertip`, `finger1-1` → `finger11`.
pub fn normalise(name: &str) -> (String, Option<HandSide>) {
    let name = name.rsplit(':').next().unwrap_or(name);
    let mut s = String::with_capacity(name.len());
    for c in name.chars() {
        let c = if matches!(c, '-' | '.' | ' ' | '_') { '_' } else { c.to_ascii_lowercase() };
        if !(c == '_' && (s.is_empty() || s.ends_with('_'))) {
            s.push(c);
        }
    }
    let mut s = s.trim_end_matches('_');
    if let Some(rest) = s.strip_prefix("mixamorig") {
        s = rest.trim_start_matches(|c: char| c.is_ascii_digit() || c == '_');
    }
    let mut side = None;
    for (suffix, which) in [("_left", HandSide::Left), ("_right", HandSide::Right), ("_l", HandSide::Left), ("_r", HandSide::Right)] {
        if let Some(stem) = s.strip_suffix(suffix) {
            (s, side) = (stem, Some(which));
            break;
        }
    }
    for (prefix, which) in [("left", HandSide::Left), ("right", HandSide::Right), ("l_", HandSide::Left), ("r_", HandSide::Right)] {
        if let Some(rest) = s.strip_prefix(prefix) {
            (s, side) = (rest, side.or(Some(which)));
            break;
        }
    }
    (s.chars().filter(|&c| c != '_').collect(), side)
}

/// Finds bones by name under [`normalise`], preferring a bone of the hand's own side.
struct Matcher<'a> {
    skeleton: &'a Skeleton,
    keys: Vec<(String, Option<HandSide>)>,
    side: HandSide,
}

impl<'a> Matcher<'a> {
    fn new(skeleton: &'a Skeleton, side: HandSide) -> Self {
        Self { skeleton, keys: skeleton.bones.iter().map(|b| normalise(&b.name)).collect(), side }
    }

    fn find(&self, name: &str) -> Option<usize> {
        let (key, _) = normalise(name);
        let rank = |s: &Option<HandSide>| match s {
            Some(s) if *s == self.side => 0,
            None => 1,
            Some(_) => 2,
        };
        self.keys.iter().enumerate().filter(|(_, (k, _))| *k == key).min_by_key(|(i, (_, s))| (rank(s), *i)).map(|(i, _)| i)
    }

    /// The bone of each role whose name `name_of` gives and the file has.
    fn resolve(&self, name_of: impl Fn(usize) -> Option<String>) -> Vec<Option<usize>> {
        (0..ROLE_COUNT).map(|r| name_of(r).and_then(|n| self.find(&n))).collect()
    }

    /// A file bone that looks like `name`, for "did you mean".
    fn suggest(&self, name: &str) -> Option<&'a str> {
        crate::rig::did_you_mean(name, self.skeleton.bones.iter().map(|b| b.name.as_str()))
    }
}

/// Where a hand's role names came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum JointNames {
    /// A built-in scheme, recognised from the bone names.
    Scheme(&'static Scheme),
    /// A joint map file (`--joint-map`).
    Map(PathBuf),
    /// The keypoints the file stores (a file synthgen wrote) under names no scheme knows.
    Stored,
}

impl JointNames {
    /// What `inspect` reports: the scheme's id, `joint-map` or `stored`.
    pub fn id(&self) -> &'static str {
        match self {
            JointNames::Scheme(s) => s.id,
            JointNames::Map(_) => "joint-map",
            JointNames::Stored => "stored",
        }
    }
}

impl std::fmt::Display for JointNames {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            JointNames::Scheme(s) => write!(f, "{} ({})", s.id, s.title),
            JointNames::Map(path) => write!(f, "joint map {}", path.display()),
            JointNames::Stored => write!(f, "stored keypoints (no known joint names)"),
        }
    }
}

/// Which bone of one skeleton plays each role, and by which naming.
#[derive(Clone, Debug, PartialEq)]
pub struct JointMapping {
    /// The naming that gave the roles.
    pub names: JointNames,
    /// Bone index per role ([`role_name`] order); `None` where the rig has no such bone
    /// (a fingertip without a tip joint, a rig without metacarpals).
    pub bones: Vec<Option<usize>>,
}

impl JointMapping {
    /// The bone playing role `name`, if any.
    pub fn bone(&self, name: &str) -> Option<usize> {
        role_index(name).and_then(|r| self.bones[r])
    }

    /// Whether keypoint `k` can be made: its bone's head, or for a fingertip a tip joint
    /// or the bone of the joint before it (whose far end the tip vertex caps).
    fn maps_keypoint(&self, k: usize) -> bool {
        self.bones[k].is_some() || (is_fingertip(k) && self.bones[k - 1].is_some())
    }

    /// How many of the 21 keypoints this mapping can make.
    pub fn keypoints_mapped(&self) -> usize {
        (0..21).filter(|&k| self.maps_keypoint(k)).count()
    }

    /// The mapping that keypoints stored in a file imply: each bone-head keypoint's bone.
    fn stored(keypoints: &[Keypoint; 21]) -> Self {
        let mut bones = vec![None; ROLE_COUNT];
        for (k, kp) in keypoints.iter().enumerate() {
            if let Keypoint::BoneHead(b) = kp {
                bones[k] = Some(*b);
            }
        }
        JointMapping { names: JointNames::Stored, bones }
    }

    /// The 21 keypoints of a rig that maps them all (the hand file at `path`): bone heads,
    /// and for a fingertip without a tip joint the vertex farthest along the finger's last bone.
    pub(crate) fn keypoints(&self, path: &Path, mesh: &TriMesh, skin: &[SkinInfluences], skeleton: &Skeleton) -> Result<[Keypoint; 21], AssetError> {
        let invalid = |problem: String| AssetError::Invalid { path: path.to_path_buf(), problem };
        let mut out = [Keypoint::BoneHead(0); 21];
        for (k, slot) in out.iter_mut().enumerate() {
            *slot = match (self.bones[k], is_fingertip(k).then(|| self.bones[k - 1]).flatten()) {
                (Some(b), _) => Keypoint::BoneHead(b),
                (None, Some(last)) => Keypoint::Vertex(super::bake::tip_vertex(mesh, skin, skeleton, last).ok_or_else(|| {
                    invalid(format!("no vertex is moved mostly by {}, so {} has no fingertip vertex", skeleton.bones[last].name, KEYPOINT_NAMES[k]))
                })?),
                (None, None) => return Err(invalid(format!("no bone plays {}", KEYPOINT_NAMES[k]))),
            };
        }
        Ok(out)
    }
}

/// The first built-in scheme that maps all 21 keypoints of `skeleton`, or else the closest
/// one (most keypoints, first in [`SCHEMES`] on a tie) with how far it got.
pub fn detect(skeleton: &Skeleton, side: HandSide) -> Result<JointMapping, Box<Closest>> {
    let matcher = Matcher::new(skeleton, side);
    let tries: Vec<JointMapping> =
        SCHEMES.iter().map(|&scheme| JointMapping { names: JointNames::Scheme(scheme), bones: matcher.resolve(|r| scheme.bone(r, side)) }).collect();
    if let Some(found) = tries.iter().find(|m| m.keypoints_mapped() == 21) {
        return Ok(found.clone());
    }
    let unmapped_by_all = (0..21).filter(|&k| tries.iter().all(|m| !m.maps_keypoint(k))).collect();
    let best = tries.iter().map(JointMapping::keypoints_mapped).max().unwrap_or(0);
    let closest = tries.into_iter().find(|m| m.keypoints_mapped() == best).expect("at least one scheme");
    let JointNames::Scheme(scheme) = closest.names else { unreachable!("built-in schemes only") };
    Err(Box::new(Closest { scheme, bones: closest.bones, unmapped_by_all }))
}

/// How close the nearest built-in scheme came to a rig that none maps.
#[derive(Clone, Debug, PartialEq)]
pub struct Closest {
    /// The scheme that maps the most keypoints.
    pub scheme: &'static Scheme,
    /// What the scheme found, per role.
    pub bones: Vec<Option<usize>>,
    /// The keypoints that no scheme maps.
    pub unmapped_by_all: Vec<usize>,
}

impl Closest {
    /// The error for the hand file at `path`: what is missing, and a joint map to start from.
    pub(crate) fn into_error(self, path: &Path, skeleton: &Skeleton, side: HandSide) -> AssetError {
        let scheme = self.scheme;
        let mapping = JointMapping { names: JointNames::Scheme(scheme), bones: self.bones };
        // What the scheme calls a keypoint's bone; a tip can also be the vertex capping the last bone.
        let expected = |k: usize| {
            let last = if is_fingertip(k) { scheme.bone(k - 1, side) } else { None };
            match (scheme.bone(k, side), last) {
                (Some(tip), Some(last)) => format!("{tip}, or {last} for the tip vertex"),
                (None, Some(last)) => format!("{last}, for the tip vertex"),
                (Some(bone), None) => bone,
                (None, None) => "no bone in this scheme".into(),
            }
        };
        let missing = (0..21).filter(|&k| !mapping.maps_keypoint(k)).map(|k| format!("{} ({})", KEYPOINT_NAMES[k], expected(k))).collect();
        AssetError::UnmappedJoints {
            path: path.to_path_buf(),
            unmapped_by_all: self.unmapped_by_all.iter().map(|&k| KEYPOINT_NAMES[k]).collect(),
            closest: scheme.id,
            mapped: mapping.keypoints_mapped(),
            missing,
            snippet: snippet(path, skeleton, side, scheme, &mapping),
        }
    }
}

/// The text of [`AssetError::UnmappedJoints`] after the file name.
pub(crate) fn unmapped_message(unmapped_by_all: &[&str], closest: &str, mapped: usize, missing: &[String], snippet: &str) -> String {
    let known = SCHEMES.iter().map(|s| s.id).collect::<Vec<_>>().join(", ");
    let what = if unmapped_by_all.is_empty() {
        format!("each keypoint has a bone under one of the known namings ({known}), but no one naming has all 21")
    } else {
        format!("no known naming ({known}) has a bone for {}", unmapped_by_all.join(", "))
    };
    format!(
        "{what}.\nClosest: {closest}, which maps {mapped} of 21 and lacks {}.\nSay which bone is which in a joint map \
         (--joint-map FILE.toml), such as this one, filled in from {closest}:\n\n{}",
        missing.join(", "),
        snippet.trim_end()
    )
}

/// A joint map TOML to start from: the closest scheme's matches filled in, the rest as
/// commented lines with what the scheme would call them, the file's bones in a comment.
fn snippet(path: &Path, skeleton: &Skeleton, side: HandSide, scheme: &Scheme, mapping: &JointMapping) -> String {
    let file = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
    let mut out = String::new();
    let _ = writeln!(out, "# Joint map for {file}, filled in from {} ({}): role = \"bone name in the file\".", scheme.id, scheme.title);
    let _ = writeln!(out, "# Name a bone for each commented keypoint and pass this file with --joint-map. Fingertips");
    let _ = writeln!(out, "# and the roles after little_tip are optional: without a tip joint, a fingertip is the skin");
    let _ = writeln!(out, "# vertex farthest along the bone of the joint before it.");
    let mut line = String::from("# The file's bones:");
    for (i, b) in skeleton.bones.iter().enumerate() {
        let item = format!(" {}{}", b.name, if i + 1 < skeleton.bones.len() { "," } else { "" });
        if line.len() + item.len() > 96 {
            let _ = writeln!(out, "{line}");
            line = String::from("#  ");
        }
        line.push_str(&item);
    }
    let _ = writeln!(out, "{line}");
    for r in 0..ROLE_COUNT {
        let role = role_name(r);
        match mapping.bones[r] {
            Some(b) => {
                let _ = writeln!(out, "{role} = {}", toml_string(&skeleton.bones[b].name));
            }
            None => {
                let hint = match (required(r), scheme.bone(r, side)) {
                    (true, Some(name)) => format!("{}: {name}", scheme.id),
                    (true, None) => "required".into(),
                    (false, Some(name)) => format!("optional; {}: {name}", scheme.id),
                    (false, None) if r < 21 => "optional: a tip joint".into(),
                    (false, None) => "optional".into(),
                };
                let _ = writeln!(out, "# {role} = \"\"  # {hint}");
            }
        }
    }
    out
}

/// A TOML basic string.
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// Role → bone name for a rig no built-in scheme fits, read from a TOML file.
///
/// The file is one flat table, `role = "bone name"`, with the roles of [`role_name`]:
/// every keypoint but the five tips is required; a tip names a tip joint; the
/// [`EXTRA_ROLES`] are optional. Names are matched as [`normalise`] says, so one map
/// serves both hands.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JointMap {
    /// The file it came from, for messages.
    pub path: PathBuf,
    /// (role, bone name), in role order.
    pub bones: Vec<(usize, String)>,
}

impl JointMap {
    /// Reads and checks a joint map file, before any hand is loaded.
    pub fn read(path: &Path) -> Result<Self, AssetError> {
        let text = std::fs::read_to_string(path).map_err(|e| AssetError::cause(format!("cannot read joint map {}", path.display()), e))?;
        Self::parse(path, &text)
    }

    /// Parses joint map TOML; `path` is what messages name.
    pub fn parse(path: &Path, text: &str) -> Result<Self, AssetError> {
        let invalid = |problem: String| AssetError::JointMap { path: path.to_path_buf(), problem };
        let table: BTreeMap<String, String> = toml::from_str(text)
            .map_err(|e| AssetError::cause(format!("joint map {}: not a TOML table of role = \"bone name\"", path.display()), e))?;
        let mut bones = Vec::with_capacity(table.len());
        for (role, bone) in table {
            let r = role_index(&role).ok_or_else(|| {
                let hint =
                    crate::rig::did_you_mean(&role, (0..ROLE_COUNT).map(role_name)).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default();
                invalid(format!("unknown role `{role}`{hint}; the roles are {}", (0..ROLE_COUNT).map(role_name).collect::<Vec<_>>().join(", ")))
            })?;
            bones.push((r, bone));
        }
        bones.sort();
        let absent: Vec<&str> = (0..ROLE_COUNT).filter(|&r| required(r) && !bones.iter().any(|(b, _)| *b == r)).map(role_name).collect();
        if !absent.is_empty() {
            return Err(invalid(format!("no bone for {}: every keypoint but the fingertips needs one", absent.join(", "))));
        }
        Ok(JointMap { path: path.to_path_buf(), bones })
    }

    /// The mapping this map gives `skeleton` (the hand file at `hand`); every bone it names must exist.
    pub(crate) fn apply(&self, hand: &Path, skeleton: &Skeleton, side: HandSide) -> Result<JointMapping, AssetError> {
        let matcher = Matcher::new(skeleton, side);
        let mut bones = vec![None; ROLE_COUNT];
        let mut missing = Vec::new();
        for (r, name) in &self.bones {
            match matcher.find(name) {
                Some(b) => bones[*r] = Some(b),
                None => {
                    let hint = matcher.suggest(name).map(|s| format!("; did you mean \"{s}\"?")).unwrap_or_default();
                    missing.push(format!("\"{name}\" ({}{hint})", role_name(*r)));
                }
            }
        }
        if !missing.is_empty() {
            return Err(AssetError::JointMapBones {
                map: self.path.clone(),
                hand: hand.to_path_buf(),
                missing,
                bones: skeleton.bones.iter().map(|b| b.name.clone()).collect(),
            });
        }
        Ok(JointMapping { names: JointNames::Map(self.path.clone()), bones })
    }
}

/// The keypoints and role mapping of an assembled hand: from a joint map if one is given
/// (it wins over keypoints the file stores), else the stored keypoints with whichever
/// scheme names the bones, else the first scheme that maps all 21.
pub(crate) fn keypoints_and_mapping(
    path: &Path,
    side: HandSide,
    mesh: &TriMesh,
    skin: &[SkinInfluences],
    skeleton: &Skeleton,
    stored: Option<[Keypoint; 21]>,
    joint_map: Option<&JointMap>,
) -> Result<([Keypoint; 21], JointMapping), AssetError> {
    let derive = |mapping: JointMapping| Ok((mapping.keypoints(path, mesh, skin, skeleton)?, mapping));
    match (joint_map, stored) {
        (Some(map), _) => derive(map.apply(path, skeleton, side)?),
        (None, Some(k)) => Ok((k, detect(skeleton, side).unwrap_or_else(|_| JointMapping::stored(&k)))),
        (None, None) => derive(detect(skeleton, side).map_err(|closest| closest.into_error(path, skeleton, side))?),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalising_drops_namespace_side_case_and_separators() {
        assert_eq!(normalise("mixamorig:RightHandIndex1"), ("handindex1".into(), Some(HandSide::Right)));
        assert_eq!(normalise("mixamorig_LeftHandThumb4"), ("handthumb4".into(), Some(HandSide::Left)));
        assert_eq!(normalise("f_index.01.L"), ("findex01".into(), Some(HandSide::Left)));
        assert_eq!(normalise("finger1-1.R"), ("finger11".into(), Some(HandSide::Right)));
        assert_eq!(normalise("finger1-1"), ("finger11".into(), None));
        assert_eq!(normalise("index-finger-tip"), ("indexfingertip".into(), None));
        assert_eq!(normalise("right_pinky3"), ("pinky3".into(), Some(HandSide::Right)));
        assert_eq!(normalise("ring-finger-metacarpal"), ("ringfingermetacarpal".into(), None));
        assert_eq!(normalise("little"), ("little".into(), None));
    }

    #[test]
    fn every_scheme_names_each_joint_keypoint_once_and_only_known_roles() {
        for scheme in SCHEMES {
            for (role, _) in scheme.bones {
                assert!(role_index(role).is_some(), "{}: unknown role {role}", scheme.id);
                assert_eq!(scheme.bones.iter().filter(|(r, _)| r == role).count(), 1, "{}: {role} twice", scheme.id);
            }
            for r in (0..ROLE_COUNT).filter(|&r| required(r)) {
                assert!(scheme.bone(r, HandSide::Right).is_some(), "{}: no bone for {}", scheme.id, role_name(r));
            }
            // Both sides normalise to the same names, so one table serves both hands.
            for (_, name) in scheme.bones {
                assert_eq!(normalise(&spell(name, HandSide::Left)).0, normalise(&spell(name, HandSide::Right)).0);
            }
        }
    }

    #[test]
    fn no_two_schemes_give_one_bone_name_different_roles() {
        let mut seen: BTreeMap<String, (&str, &str)> = BTreeMap::new();
        for scheme in SCHEMES {
            for (role, name) in scheme.bones {
                let key = normalise(&spell(name, HandSide::Right)).0;
                if let Some((other, other_role)) = seen.insert(key.clone(), (scheme.id, role)) {
                    assert_eq!(other_role, *role, "{key}: {other} says {other_role}, {} says {role}", scheme.id);
                }
            }
        }
    }

    #[test]
    fn a_joint_map_needs_every_joint_keypoint_and_known_roles() {
        let path = Path::new("map.toml");
        let full: String = MAKEHUMAN.bones.iter().map(|(r, b)| format!("{r} = \"{b}\"\n")).collect();
        assert_eq!(JointMap::parse(path, &full).unwrap().bones.len(), MAKEHUMAN.bones.len());
        let err = JointMap::parse(path, &full.replace("thumb_ip = \"finger1-3\"\n", "")).unwrap_err().to_string();
        assert!(err.contains("map.toml") && err.contains("no bone for thumb_ip"), "{err}");
        let err = JointMap::parse(path, &format!("{full}thumb_base = \"x\"\n")).unwrap_err().to_string();
        assert!(err.contains("map.toml") && err.contains("unknown role `thumb_base`"), "{err}");
        let err = JointMap::parse(path, "wrist = 3").unwrap_err();
        assert!(err.to_string().contains("map.toml") && std::error::Error::source(&err).is_some(), "{err}");
    }
}
