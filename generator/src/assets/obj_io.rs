//! OBJ hands (with a skin file beside them) in, posed meshes out as OBJ or PLY.
//!
//! The skin file `<stem>.skin.json` next to `<stem>.obj` holds what OBJ cannot:
//! `{"side": "right", "bones": [{"name", "parent", "head", "tail"}], "weights": {"bone": [[vertex, weight], …]}}`
//! with vertex indices into the OBJ's `v` list (0-based) and positions in metres.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use handmesh::{weld_by_position, TriMesh};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Deserialize;

use super::{AssetError, Bone, HandAsset, HandSide, JointMap, Skeleton};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SkinFile {
    side: HandSide,
    bones: Vec<SkinBone>,
    weights: BTreeMap<String, Vec<(u32, f32)>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SkinBone {
    name: String,
    parent: Option<String>,
    head: [f64; 3],
    tail: [f64; 3],
}

/// A bone frame with y along the bone and no roll, for files that give only head and tail.
fn frame_along(head: Vector3<f64>, tail: Vector3<f64>) -> UnitQuaternion<f64> {
    let y = (tail - head).normalize();
    let helper = if y.x.abs() < 0.9 { Vector3::x() } else { Vector3::z() };
    let z = helper.cross(&y).normalize();
    let x = y.cross(&z);
    UnitQuaternion::from_matrix(&Matrix3::from_columns(&[x, y, z]))
}

/// An OBJ's geometry as the file lists it: positions in `v` order (what skin weights and
/// dense labels index; tobj, for one, renumbers them by first use), polygons
/// fan-triangulated, and each triangle corner's texture coordinate ([0, 0] where none).
#[derive(Clone, Debug, PartialEq)]
pub struct ObjGeometry {
    /// Vertex positions in `v` order, as the file gives them (not welded).
    pub positions: Vec<[f32; 3]>,
    /// Triangles as indices into `positions`, in the file's winding.
    pub triangles: Vec<[u32; 3]>,
    /// Texture coordinate of each triangle corner, parallel to `triangles`.
    pub corner_uvs: Vec<[[f32; 2]; 3]>,
}

/// Reads every polygon of an OBJ file (all objects and groups together).
pub fn read_obj(path: &Path) -> Result<ObjGeometry, AssetError> {
    let invalid = |problem: String| AssetError::Invalid { path: path.to_path_buf(), problem };
    let file = std::fs::File::open(path).map_err(|source| AssetError::Io { path: path.to_path_buf(), source })?;
    let raw =
        obj::raw::parse_obj(std::io::BufReader::new(file)).map_err(|e| AssetError::cause(format!("{}: not a readable OBJ", path.display()), e))?;
    let uv = |t: usize| raw.tex_coords.get(t).map_or([0.0, 0.0], |&(u, v, _)| [u, v]);
    let mut geometry =
        ObjGeometry { positions: raw.positions.iter().map(|&(x, y, z, _)| [x, y, z]).collect(), triangles: Vec::new(), corner_uvs: Vec::new() };
    for polygon in &raw.polygons {
        let corners: Vec<(usize, [f32; 2])> = match polygon {
            obj::raw::object::Polygon::P(c) => c.iter().map(|&p| (p, [0.0, 0.0])).collect(),
            obj::raw::object::Polygon::PT(c) => c.iter().map(|&(p, t)| (p, uv(t))).collect(),
            obj::raw::object::Polygon::PN(c) => c.iter().map(|&(p, _)| (p, [0.0, 0.0])).collect(),
            obj::raw::object::Polygon::PTN(c) => c.iter().map(|&(p, t, _)| (p, uv(t))).collect(),
        };
        for k in 1..corners.len().saturating_sub(1) {
            let [a, b, c] = [corners[0], corners[k], corners[k + 1]];
            geometry.triangles.push([a.0, b.0, c.0].map(|v| v as u32));
            geometry.corner_uvs.push([a.1, b.1, c.1]);
        }
    }
    if let Some(i) = geometry.positions.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(invalid(format!("vertex {i} has a non-finite position {:?}", geometry.positions[i])));
    }
    if geometry.triangles.is_empty() {
        return Err(invalid("the mesh is empty (no faces)".into()));
    }
    Ok(geometry)
}

/// Reads `<stem>.obj` and `<stem>.skin.json` as a hand; bone roles from `joint_map` or the joint names.
pub fn read_obj_with_skin(path: &Path, joint_map: Option<&JointMap>) -> Result<HandAsset, AssetError> {
    let invalid = |p: &Path, problem: String| AssetError::Invalid { path: p.to_path_buf(), problem };
    let skin_path = path.with_extension("skin.json");
    let ObjGeometry { positions, triangles: tris, corner_uvs } = read_obj(path)?;
    let skin_text = std::fs::read_to_string(&skin_path)
        .map_err(|e| AssetError::cause(format!("{}: an OBJ hand needs its skin file beside it", skin_path.display()), e))?;
    let skin: SkinFile = serde_json::from_str(&skin_text).map_err(|e| AssetError::cause(skin_path.display().to_string(), e))?;

    let names: BTreeMap<&str, usize> = skin.bones.iter().enumerate().map(|(i, b)| (b.name.as_str(), i)).collect();
    let mut bones = Vec::new();
    for b in &skin.bones {
        let parent = match &b.parent {
            Some(p) => Some(*names.get(p.as_str()).ok_or_else(|| invalid(&skin_path, format!("bone {} has unknown parent {p}", b.name)))?),
            None => None,
        };
        let (head, tail) = (Vector3::from(b.head), Vector3::from(b.tail));
        if (tail - head).norm() <= 0.0 || !head.iter().chain(tail.iter()).all(|x| x.is_finite()) {
            return Err(invalid(&skin_path, format!("bone {} needs finite, distinct head and tail", b.name)));
        }
        bones.push(Bone { name: b.name.clone(), parent, head, tail, frame: frame_along(head, tail) });
    }
    let mut influences: Vec<Vec<(u16, f32)>> = vec![Vec::new(); positions.len()];
    for (bone, list) in &skin.weights {
        let b = *names.get(bone.as_str()).ok_or_else(|| invalid(&skin_path, format!("weights name unknown bone {bone}")))?;
        for &(v, w) in list {
            influences
                .get_mut(v as usize)
                .ok_or_else(|| invalid(&skin_path, format!("weights of {bone} name vertex {v}, beyond the OBJ's {} vertices", positions.len())))?
                .push((b as u16, w));
        }
    }
    let (welded, remap) = weld_by_position(&positions, &tris, 1e-7);
    let mut welded_inf = vec![Vec::new(); welded.positions.len()];
    for (i, inf) in influences.into_iter().enumerate() {
        let slot = &mut welded_inf[remap[i] as usize];
        if slot.is_empty() {
            *slot = inf;
        }
    }
    super::validate::assemble(path, skin.side, welded, corner_uvs, welded_inf, Skeleton { bones }, None, Vec::new(), String::new(), joint_map)
}

/// Writes a mesh as OBJ (by extension `.obj`) or binary-free ASCII PLY (`.ply`).
///
/// Written by hand: both are a few lines of text, and no maintained crate writes them.
pub fn write_mesh(path: &Path, mesh: &TriMesh, comment: &str) -> Result<(), AssetError> {
    write_meshes(path, &[("", mesh)], comment)
}

/// Writes several meshes into one file, atomically: in OBJ each named one as an object
/// (`o NAME`), in PLY all as one mesh (PLY has no objects).
pub fn write_meshes(path: &Path, objects: &[(&str, &TriMesh)], comment: &str) -> Result<(), AssetError> {
    let io = |e: std::io::Error| AssetError::Io { path: path.to_path_buf(), source: e };
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let vertices: usize = objects.iter().map(|(_, m)| m.positions.len()).sum();
    let faces: usize = objects.iter().map(|(_, m)| m.triangles.len()).sum();
    // First vertex index of each object in the file.
    let offsets = objects.iter().scan(0u32, |next, (_, m)| {
        let first = *next;
        *next += m.positions.len() as u32;
        Some(first)
    });
    let mut out = Vec::new();
    match ext.as_str() {
        "obj" => {
            for line in comment.lines() {
                writeln!(out, "# {line}").map_err(io)?;
            }
            for ((name, mesh), first) in objects.iter().zip(offsets) {
                if !name.is_empty() {
                    writeln!(out, "o {name}").map_err(io)?;
                }
                for p in &mesh.positions {
                    writeln!(out, "v {} {} {}", p[0], p[1], p[2]).map_err(io)?;
                }
                for t in &mesh.triangles {
                    writeln!(out, "f {} {} {}", t[0] + first + 1, t[1] + first + 1, t[2] + first + 1).map_err(io)?;
                }
            }
        }
        "ply" => {
            writeln!(out, "ply\nformat ascii 1.0").map_err(io)?;
            for line in comment.lines() {
                writeln!(out, "comment {line}").map_err(io)?;
            }
            writeln!(out, "element vertex {vertices}\nproperty float x\nproperty float y\nproperty float z").map_err(io)?;
            writeln!(out, "element face {faces}\nproperty list uchar uint vertex_indices\nend_header").map_err(io)?;
            for p in objects.iter().flat_map(|(_, m)| &m.positions) {
                writeln!(out, "{} {} {}", p[0], p[1], p[2]).map_err(io)?;
            }
            for ((_, mesh), first) in objects.iter().zip(offsets) {
                for t in &mesh.triangles {
                    writeln!(out, "3 {} {} {}", t[0] + first, t[1] + first, t[2] + first).map_err(io)?;
                }
            }
        }
        _ => return Err(AssetError::Invalid { path: path.to_path_buf(), problem: format!("unknown mesh format {ext:?}: expected .obj or .ply") }),
    }
    dataset_spec::write_atomic(path, &out).map_err(|e| io(std::io::Error::other(e)))
}
