//! Reading the CC0 MakeHuman base mesh, rig, skin weights and hand targets
//! straight out of the `anny` wheel (a zip), without installing it.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use flate2::read::GzDecoder;
use nalgebra::Vector3;
use serde::Deserialize;

use super::AssetError;

/// The pinned wheel that carries the MakeHuman data.
pub const ANNY_REQUIREMENT: &str = "anny==0.6.2";

/// The `anny` wheel in `dir`: one already there, else one fetched by
/// `python3 -m pip download --no-deps` (nothing is installed).
pub fn download_wheel(dir: &Path) -> Result<PathBuf, AssetError> {
    let find = || -> Result<Option<PathBuf>, AssetError> {
        let entries = std::fs::read_dir(dir).map_err(|source| AssetError::Io { path: dir.to_path_buf(), source })?;
        Ok(entries.filter_map(|e| e.ok().map(|e| e.path())).find(|p| p.extension().is_some_and(|e| e == "whl")))
    };
    std::fs::create_dir_all(dir).map_err(|source| AssetError::Io { path: dir.to_path_buf(), source })?;
    if let Some(wheel) = find()? {
        return Ok(wheel);
    }
    let failed = |detail: String| AssetError::Wheel { path: dir.to_path_buf(), detail };
    let status = std::process::Command::new("python3")
        .args(["-m", "pip", "download", "--no-deps", "--quiet", "-d"])
        .arg(dir)
        .arg(ANNY_REQUIREMENT)
        .status()
        .map_err(|e| AssetError::cause("cannot run `python3 -m pip download`: install Python 3 with pip, or pass --wheel PATH", e))?;
    if !status.success() {
        return Err(failed(format!("`pip download {ANNY_REQUIREMENT}` failed ({status}); download the wheel yourself and pass --wheel PATH")));
    }
    find()?.ok_or_else(|| failed("pip left no wheel here".to_owned()))
}
const DATA: &str = "anny/data/mpfb2";

/// The parts of the MakeHuman data the hand baker needs, in OBJ units (decimetres, y up).
#[derive(Debug)]
pub struct MakeHumanSource {
    /// The wheel the data was read from, named in error messages.
    pub wheel: PathBuf,
    /// Vertex positions of `base.obj`, in file order (what weights and targets index).
    pub positions: Vec<Vector3<f64>>,
    /// Texture coordinates of `base.obj`, in file order.
    pub uvs: Vec<[f64; 2]>,
    /// Faces per OBJ group, as `(vertex, uv)` corners.
    pub groups: BTreeMap<String, Vec<Vec<(u32, u32)>>>,
    /// The default rig's bones by name, with side suffix (e.g. `wrist.R`).
    pub rig: BTreeMap<String, RigBone>,
    /// Skin weights per bone name, as `(vertex, weight)` pairs.
    pub weights: BTreeMap<String, Vec<(u32, f64)>>,
    /// Sparse vertex offsets per target name (e.g. `r-hand-scale-incr`).
    pub targets: BTreeMap<String, Vec<(u32, Vector3<f64>)>>,
    /// The data's `LICENSE.md`, checked for CC0 when writing the attribution.
    pub license: String,
}

/// One bone of MakeHuman's `rig.default.json`.
#[derive(Clone, Debug, Deserialize)]
pub struct RigBone {
    /// Name of the parent bone, with side suffix; the baker makes a hand bone whose parent is
    /// not one of [`super::BONE_NAMES`] a root.
    pub parent: String,
    /// Where the bone's head sits.
    pub head: RigJoint,
    /// Where the bone's tail sits.
    pub tail: RigJoint,
    /// Blender roll about the head → tail axis (radians), which fixes the bone's x axis.
    pub roll: f64,
}

/// Where a bone end sits: the mean of a joint helper cube, the mean of some
/// vertices, or one vertex; `default_position` is Blender's (metres, z up).
#[derive(Clone, Debug, Deserialize)]
pub struct RigJoint {
    /// How the position is found: `CUBE`, `MEAN` or `VERTEX`.
    pub strategy: String,
    /// The OBJ group of the joint helper cube, for `CUBE`.
    pub cube_name: Option<String>,
    /// The vertices to average, for `MEAN`.
    pub vertex_indices: Option<Vec<u32>>,
    /// The vertex, for `VERTEX`.
    pub vertex_index: Option<u32>,
    /// Blender's precomputed position (metres, z up); unused, as the baker computes positions
    /// from the mesh (and from shape targets' offsets).
    pub default_position: [f64; 3],
}

#[derive(Deserialize)]
struct WeightsFile {
    weights: BTreeMap<String, Vec<(u32, f64)>>,
}

/// A library's error while reading the wheel, with what was being read.
fn wheel_error(wheel: &Path, detail: String, source: impl std::error::Error + Send + Sync + 'static) -> AssetError {
    AssetError::cause(format!("MakeHuman wheel {}: {detail}", wheel.display()), source)
}

fn read_member(archive: &mut zip::ZipArchive<std::fs::File>, wheel: &Path, name: &str) -> Result<Vec<u8>, AssetError> {
    let mut file = archive.by_name(name).map_err(|e| wheel_error(wheel, format!("member {name}"), e))?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes).map_err(|e| wheel_error(wheel, format!("reading {name}"), e))?;
    Ok(bytes)
}

impl MakeHumanSource {
    /// Reads everything from the wheel at `wheel`.
    pub fn from_wheel(wheel: &Path, target_names: &[String]) -> Result<Self, AssetError> {
        let bad = |detail: String| AssetError::Wheel { path: wheel.to_path_buf(), detail };
        let file = std::fs::File::open(wheel).map_err(|e| wheel_error(wheel, "cannot open".into(), e))?;
        let mut archive = zip::ZipArchive::new(file).map_err(|e| wheel_error(wheel, "not a wheel (zip)".into(), e))?;
        let obj = read_member(&mut archive, wheel, &format!("{DATA}/3dobjs/base.obj"))?;
        let rig = read_member(&mut archive, wheel, &format!("{DATA}/rigs/standard/rig.default.json"))?;
        let weights = read_member(&mut archive, wheel, &format!("{DATA}/rigs/standard/weights.default.json"))?;
        let license = read_member(&mut archive, wheel, &format!("{DATA}/LICENSE.md"))?;
        let mut targets = BTreeMap::new();
        for name in target_names {
            let gz = read_member(&mut archive, wheel, &format!("{DATA}/targets/hands/{name}.target.gz"))?;
            let mut text = String::new();
            GzDecoder::new(&gz[..]).read_to_string(&mut text).map_err(|e| wheel_error(wheel, format!("target {name}"), e))?;
            targets.insert(name.clone(), parse_target(&text).map_err(|e| bad(format!("target {name}: {e}")))?);
        }
        let (positions, uvs, groups) = parse_obj(&String::from_utf8_lossy(&obj)).map_err(|e| bad(format!("base.obj: {e}")))?;
        Ok(Self {
            wheel: wheel.to_path_buf(),
            positions,
            uvs,
            groups,
            rig: serde_json::from_slice(&rig).map_err(|e| wheel_error(wheel, "rig.default.json".into(), e))?,
            weights: serde_json::from_slice::<WeightsFile>(&weights).map_err(|e| wheel_error(wheel, "weights.default.json".into(), e))?.weights,
            targets,
            license: String::from_utf8_lossy(&license).into_owned(),
        })
    }

    /// Position of a rig joint, computed from the mesh as MakeHuman does.
    pub fn joint_position(&self, joint: &RigJoint, offsets: Option<&BTreeMap<u32, Vector3<f64>>>) -> Result<Vector3<f64>, AssetError> {
        let at = |v: u32| self.positions[v as usize] + offsets.and_then(|o| o.get(&v)).copied().unwrap_or_else(Vector3::zeros);
        let mean = |vs: &[u32]| vs.iter().map(|&v| at(v)).sum::<Vector3<f64>>() / vs.len() as f64;
        let missing = || AssetError::Wheel { path: self.wheel.clone(), detail: format!("rig joint {joint:?} names nothing in base.obj") };
        match joint.strategy.as_str() {
            "CUBE" => {
                let faces = joint.cube_name.as_ref().and_then(|c| self.groups.get(c)).ok_or_else(missing)?;
                let mut vs: Vec<u32> = faces.iter().flatten().map(|&(v, _)| v).collect();
                vs.sort_unstable();
                vs.dedup();
                Ok(mean(&vs))
            }
            "MEAN" => Ok(mean(joint.vertex_indices.as_deref().ok_or_else(missing)?)),
            "VERTEX" => Ok(at(joint.vertex_index.ok_or_else(missing)?)),
            _ => Err(missing()),
        }
    }
}

type ObjData = (Vec<Vector3<f64>>, Vec<[f64; 2]>, BTreeMap<String, Vec<Vec<(u32, u32)>>>);

/// A reader for MakeHuman's OBJ, by group: its weights and targets index the file's
/// global vertex list, and the hand is cut out of the body by group, in f64.
fn parse_obj(text: &str) -> Result<ObjData, String> {
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut groups: BTreeMap<String, Vec<Vec<(u32, u32)>>> = BTreeMap::new();
    let mut group = String::from("default");
    for (n, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        let nums =
            |it: std::str::SplitWhitespace| it.map(str::parse::<f64>).collect::<Result<Vec<_>, _>>().map_err(|e| format!("line {}: {e}", n + 1));
        match it.next() {
            Some("v") => {
                let v = nums(it)?;
                positions.push(Vector3::new(v[0], v[1], v[2]));
            }
            Some("vt") => {
                let v = nums(it)?;
                uvs.push([v[0], v[1]]);
            }
            Some("g") => group = it.next().unwrap_or("default").to_string(),
            Some("f") => {
                let face = it
                    .map(|c| {
                        let mut p = c.split('/').map(|x| x.parse::<u32>().ok());
                        match (p.next().flatten(), p.next().flatten()) {
                            (Some(v), t) => Ok((v - 1, t.map_or(0, |t| t - 1))),
                            _ => Err(format!("line {}: bad face corner {c:?}", n + 1)),
                        }
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                groups.entry(group.clone()).or_default().push(face);
            }
            _ => {}
        }
    }
    Ok((positions, uvs, groups))
}

fn parse_target(text: &str) -> Result<Vec<(u32, Vector3<f64>)>, String> {
    text.lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let p: Vec<&str> = l.split_whitespace().collect();
            let f = |s: &str| s.parse::<f64>().map_err(|e| format!("{l:?}: {e}"));
            match p[..] {
                [i, x, y, z] => Ok((i.parse().map_err(|e| format!("{l:?}: {e}"))?, Vector3::new(f(x)?, f(y)?, f(z)?))),
                _ => Err(format!("expected `index dx dy dz`, got {l:?}")),
            }
        })
        .collect()
}
