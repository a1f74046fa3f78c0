//! Hand assets as glTF 2.0 binaries: a skinned mesh with UVs, joints with
//! rest transforms and inverse bind matrices, shape targets as morph targets,
//! and what glTF has no slot for (keypoints, bone tails, head offsets of the
//! shape targets) under `extras.synthgen` of the mesh.
//!
//! UV seams split vertices in glTF. The welded vertices come first, in label
//! order, and the seam copies after them, so welding by first appearance on
//! load gives back the label indices exactly.

use std::collections::BTreeMap;
use std::path::Path;

use gltf::json::{self, validation::Checked::Valid, validation::USize64};
use handmesh::weld_by_position;
use nalgebra::{Isometry3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{AssetError, Bone, HandAsset, HandSide, JointMap, Keypoint, ShapeTarget, Skeleton};

/// Welding tolerance on load: seam copies are bit-identical, distinct vertices are far apart.
const WELD_TOLERANCE: f32 = 1e-7;

/// What glTF has no slot for.
#[derive(Debug, Serialize, Deserialize)]
struct Extras {
    side: Option<HandSide>,
    #[serde(default)]
    keypoints: Option<Vec<Keypoint>>,
    #[serde(default)]
    bone_tails: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    head_offsets: Option<Vec<Vec<[f32; 3]>>>,
}

#[derive(Debug, Serialize, Deserialize)]
struct MeshExtras {
    #[serde(rename = "targetNames", default)]
    target_names: Vec<String>,
    synthgen: Option<Extras>,
}

struct BinWriter {
    bin: Vec<u8>,
    root: json::Root,
}

impl BinWriter {
    fn view(&mut self, bytes: &[u8], target: Option<json::buffer::Target>) -> json::Index<json::buffer::View> {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: None,
        })
    }

    fn accessor<const N: usize, T: bytemuck_like::Pod>(
        &mut self,
        items: &[[T; N]],
        component: json::accessor::ComponentType,
        kind: json::accessor::Type,
        target: Option<json::buffer::Target>,
        with_bounds: bool,
    ) -> json::Index<json::Accessor> {
        let bytes: Vec<u8> = items.iter().flatten().flat_map(|x| x.le_bytes()).collect();
        let view = self.view(&bytes, target);
        let bounds = |pick: fn(f64, f64) -> f64| {
            let mut acc = [None::<f64>; N];
            for item in items {
                for k in 0..N {
                    let x = item[k].as_f64();
                    acc[k] = Some(acc[k].map_or(x, |a| pick(a, x)));
                }
            }
            serde_json::Value::from(acc.iter().map(|a| a.unwrap_or(0.0) as f32).collect::<Vec<f32>>())
        };
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(items.len()),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: None,
            type_: Valid(kind),
            min: with_bounds.then(|| bounds(f64::min)),
            max: with_bounds.then(|| bounds(f64::max)),
            name: None,
            normalized: false,
            sparse: None,
        })
    }
}

/// Little-endian bytes of the few scalar types glTF buffers hold.
mod bytemuck_like {
    pub trait Pod: Copy {
        fn le_bytes(self) -> Vec<u8>;
        fn as_f64(self) -> f64;
    }
    impl Pod for f32 {
        fn le_bytes(self) -> Vec<u8> {
            self.to_le_bytes().to_vec()
        }
        fn as_f64(self) -> f64 {
            self as f64
        }
    }
    impl Pod for u16 {
        fn le_bytes(self) -> Vec<u8> {
            self.to_le_bytes().to_vec()
        }
        fn as_f64(self) -> f64 {
            self as f64
        }
    }
    impl Pod for u32 {
        fn le_bytes(self) -> Vec<u8> {
            self.to_le_bytes().to_vec()
        }
        fn as_f64(self) -> f64 {
            self as f64
        }
    }
}

fn rest_transform(head: &Vector3<f64>, frame: &UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*head), *frame)
}

/// Serialises a hand asset as a `.glb`. Deterministic: the same asset gives the same bytes.
pub fn write_glb(asset: &HandAsset) -> Result<Vec<u8>, AssetError> {
    use json::accessor::{ComponentType as C, Type as T};
    use json::buffer::Target;

    // Split welded vertices at UV seams: one glTF vertex per distinct (vertex, uv).
    let n = asset.mesh.positions.len();
    let mut first_uv: Vec<Option<[f32; 2]>> = vec![None; n];
    for (tri, uvs) in asset.mesh.triangles.iter().zip(&asset.corner_uvs) {
        for k in 0..3 {
            first_uv[tri[k] as usize].get_or_insert(uvs[k]);
        }
    }
    let mut wedge_of: BTreeMap<(u32, [u32; 2]), u32> = BTreeMap::new();
    let mut wedge_vertex: Vec<u32> = (0..n as u32).collect();
    let mut wedge_uv: Vec<[f32; 2]> = first_uv.iter().map(|u| u.unwrap_or([0.0; 2])).collect();
    for (v, uv) in wedge_uv.iter().enumerate() {
        wedge_of.insert((v as u32, uv.map(f32::to_bits)), v as u32);
    }
    let mut indices: Vec<[u32; 1]> = Vec::with_capacity(asset.mesh.triangles.len() * 3);
    for (tri, uvs) in asset.mesh.triangles.iter().zip(&asset.corner_uvs) {
        for k in 0..3 {
            let key = (tri[k], uvs[k].map(f32::to_bits));
            let next = wedge_vertex.len() as u32;
            let w = *wedge_of.entry(key).or_insert_with(|| {
                wedge_vertex.push(tri[k]);
                wedge_uv.push(uvs[k]);
                next
            });
            indices.push([w]);
        }
    }
    let per_wedge = |f: &dyn Fn(usize) -> [f32; 3]| wedge_vertex.iter().map(|&v| f(v as usize)).collect::<Vec<_>>();
    let normals = asset.mesh.vertex_normals();

    let mut w = BinWriter { bin: Vec::new(), root: json::Root::default() };
    let positions = w.accessor(&per_wedge(&|v| asset.mesh.positions[v]), C::F32, T::Vec3, Some(Target::ArrayBuffer), true);
    let normal_acc = w.accessor(&per_wedge(&|v| normals[v].map(|x| x as f32).into()), C::F32, T::Vec3, Some(Target::ArrayBuffer), false);
    let uv_acc = w.accessor(&wedge_uv, C::F32, T::Vec2, Some(Target::ArrayBuffer), false);
    let joints: Vec<[u16; 4]> = wedge_vertex.iter().map(|&v| asset.skin[v as usize].bones).collect();
    let joints_acc = w.accessor(&joints, C::U16, T::Vec4, Some(Target::ArrayBuffer), false);
    let weights: Vec<[f32; 4]> = wedge_vertex.iter().map(|&v| asset.skin[v as usize].weights).collect();
    let weights_acc = w.accessor(&weights, C::F32, T::Vec4, Some(Target::ArrayBuffer), false);
    let index_acc = w.accessor(&indices, C::U32, T::Scalar, Some(Target::ElementArrayBuffer), false);
    let targets: Vec<json::mesh::MorphTarget> = asset
        .shape_targets
        .iter()
        .map(|t| json::mesh::MorphTarget {
            positions: Some(w.accessor(&per_wedge(&|v| t.vertex_offsets[v]), C::F32, T::Vec3, None, true)),
            normals: None,
            tangents: None,
        })
        .collect();

    let bones = &asset.skeleton.bones;
    let rest: Vec<Isometry3<f64>> = bones.iter().map(|b| rest_transform(&b.head, &b.frame)).collect();
    let ibm: Vec<[f32; 16]> = rest
        .iter()
        .map(|r| {
            let m: Matrix4<f64> = r.inverse().to_homogeneous();
            let mut out = [0f32; 16];
            out.iter_mut().zip(m.as_slice()).for_each(|(o, &x)| *o = x as f32);
            out
        })
        .collect();
    let ibm_acc = w.accessor(&ibm, C::F32, T::Mat4, None, false);

    let mesh_extras = MeshExtras {
        target_names: asset.shape_targets.iter().map(|t| t.name.clone()).collect(),
        synthgen: Some(Extras {
            side: Some(asset.side),
            keypoints: Some(asset.keypoints.to_vec()),
            bone_tails: Some(bones.iter().map(|b| b.tail.into()).collect()),
            head_offsets: Some(asset.shape_targets.iter().map(|t| t.head_offsets.clone()).collect()),
        }),
    };
    let extras_json = serde_json::to_string(&mesh_extras)
        .and_then(serde_json::value::RawValue::from_string)
        .map_err(|e| AssetError::cause("baking the hands: serialising the mesh extras", e))?;
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), positions);
    attributes.insert(Valid(json::mesh::Semantic::Normals), normal_acc);
    attributes.insert(Valid(json::mesh::Semantic::TexCoords(0)), uv_acc);
    attributes.insert(Valid(json::mesh::Semantic::Joints(0)), joints_acc);
    attributes.insert(Valid(json::mesh::Semantic::Weights(0)), weights_acc);
    let mesh = w.root.push(json::Mesh {
        extensions: None,
        extras: Some(extras_json),
        name: Some(format!("{}_hand", asset.side.name())),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: None,
            indices: Some(index_acc),
            material: None,
            mode: Valid(json::mesh::Mode::Triangles),
            targets: (!targets.is_empty()).then_some(targets),
        }],
        weights: (!asset.shape_targets.is_empty()).then(|| vec![0.0; asset.shape_targets.len()]),
    });

    // Joint nodes first (node j = bone j), then the mesh node.
    for (j, bone) in bones.iter().enumerate() {
        let local = match bone.parent {
            Some(p) => rest[p].inverse() * rest[j],
            None => rest[j],
        };
        let q = local.rotation.coords;
        let children: Vec<json::Index<json::Node>> =
            (0..bones.len()).filter(|&c| bones[c].parent == Some(j)).map(|c| json::Index::new(c as u32)).collect();
        w.root.push(json::Node {
            name: Some(bone.name.clone()),
            translation: Some(local.translation.vector.map(|x| x as f32).into()),
            rotation: Some(json::scene::UnitQuaternion([q.x as f32, q.y as f32, q.z as f32, q.w as f32])),
            children: (!children.is_empty()).then_some(children),
            ..Default::default()
        });
    }
    let skin = w.root.push(json::Skin {
        extensions: None,
        extras: None,
        inverse_bind_matrices: Some(ibm_acc),
        joints: (0..bones.len() as u32).map(json::Index::new).collect(),
        name: Some("hand_skeleton".into()),
        skeleton: bones.iter().position(|b| b.parent.is_none()).map(|r| json::Index::new(r as u32)),
    });
    let mesh_node =
        w.root.push(json::Node { name: Some(format!("{}_hand", asset.side.name())), mesh: Some(mesh), skin: Some(skin), ..Default::default() });
    let mut scene_nodes = vec![mesh_node];
    scene_nodes.extend(bones.iter().enumerate().filter(|(_, b)| b.parent.is_none()).map(|(j, _)| json::Index::new(j as u32)));
    let scene = w.root.push(json::Scene { extensions: None, extras: None, name: None, nodes: scene_nodes });
    w.root.scene = Some(scene);
    w.root.asset = json::Asset {
        copyright: Some(asset.attribution.clone()),
        generator: Some(format!("synthgen {}", env!("CARGO_PKG_VERSION"))),
        version: "2.0".into(),
        ..Default::default()
    };
    while w.bin.len() % 4 != 0 {
        w.bin.push(0);
    }
    w.root.buffers.push(json::Buffer { byte_length: USize64::from(w.bin.len()), name: None, uri: None, extensions: None, extras: None });

    let json_bytes = w.root.to_vec().map_err(|e| AssetError::cause("baking the hands: serialising glTF", e))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length: 0 },
        json: json_bytes.into(),
        bin: Some(w.bin.into()),
    };
    glb.to_vec().map_err(|e| AssetError::cause("baking the hands: writing the glb", e))
}

/// Reads a skinned hand from glTF bytes (`.glb`, or `.gltf` with embedded buffers).
///
/// `side` overrides what the file says; without either, the file name must say `left` or `right`.
pub fn read_glb(bytes: &[u8], path: &Path, side: Option<HandSide>) -> Result<HandAsset, AssetError> {
    read_glb_with(bytes, path, side, None)
}

/// Like [`read_glb`], with the bones' roles from `joint_map` when one is given.
pub fn read_glb_with(bytes: &[u8], path: &Path, side: Option<HandSide>, joint_map: Option<&JointMap>) -> Result<HandAsset, AssetError> {
    let (doc, buffers, _) =
        gltf::import_slice(bytes).map_err(|e| AssetError::cause(format!("{}: not a readable glTF 2.0 file", path.display()), e))?;
    read_document(&doc, &buffers, path, Side { given: side, unsaid: None }, joint_map)
}

/// Reads a skinned hand from a `.glb` or `.gltf` file, resolving external buffers beside it;
/// bone roles from `joint_map` when one is given, else from the joint names. `unsaid` is the
/// side of a file whose extras and name do not say.
pub fn read_file(path: &Path, unsaid: Option<HandSide>, joint_map: Option<&JointMap>) -> Result<HandAsset, AssetError> {
    let (doc, buffers, _) = gltf::import(path).map_err(|e| AssetError::cause(format!("{}: not a readable glTF 2.0 file", path.display()), e))?;
    read_document(&doc, &buffers, path, Side { given: None, unsaid }, joint_map)
}

/// Which hand a document is: `given` overrides what the file says (extras, then name),
/// `unsaid` is taken where it says nothing.
struct Side {
    given: Option<HandSide>,
    unsaid: Option<HandSide>,
}

fn read_document(
    doc: &gltf::Document,
    buffers: &[gltf::buffer::Data],
    path: &Path,
    side: Side,
    joint_map: Option<&JointMap>,
) -> Result<HandAsset, AssetError> {
    let invalid = |problem: String| AssetError::Invalid { path: path.to_path_buf(), problem };
    let node = doc.nodes().find(|n| n.mesh().is_some() && n.skin().is_some()).ok_or_else(|| {
        invalid(if doc.meshes().len() == 0 {
            "the file holds no mesh".into()
        } else {
            "no mesh has a skin: a hand must be a skinned mesh (glTF `skin` with joints)".into()
        })
    })?;
    let (mesh, skin) = (node.mesh().expect("checked"), node.skin().expect("checked"));
    let primitive =
        mesh.primitives().find(|p| p.mode() == gltf::mesh::Mode::Triangles).ok_or_else(|| invalid("the mesh has no triangle primitive".into()))?;
    let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));

    let raw_positions: Vec<[f32; 3]> = reader.read_positions().ok_or_else(|| invalid("the mesh has no POSITION attribute".into()))?.collect();
    if raw_positions.is_empty() {
        return Err(invalid("the mesh is empty (no vertices)".into()));
    }
    if let Some(i) = raw_positions.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(invalid(format!("vertex {i} has a non-finite position {:?}", raw_positions[i])));
    }
    let raw_indices: Vec<u32> = match reader.read_indices() {
        Some(ix) => ix.into_u32().collect(),
        None => (0..raw_positions.len() as u32).collect(),
    };
    if raw_indices.len() < 3 || raw_indices.len() % 3 != 0 {
        return Err(invalid(format!("the mesh has {} indices, not a positive multiple of 3", raw_indices.len())));
    }
    if let Some(&i) = raw_indices.iter().find(|&&i| i as usize >= raw_positions.len()) {
        return Err(invalid(format!("triangle index {i} is out of range for {} vertices", raw_positions.len())));
    }
    let raw_tris: Vec<[u32; 3]> = raw_indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let raw_uvs: Vec<[f32; 2]> = match reader.read_tex_coords(0) {
        Some(t) => t.into_f32().collect(),
        None => vec![[0.0; 2]; raw_positions.len()],
    };

    // Skin influences from every JOINTS_n/WEIGHTS_n set.
    let mut influences: Vec<Vec<(u16, f32)>> = vec![Vec::new(); raw_positions.len()];
    for set in 0.. {
        let (Some(j), Some(wt)) = (reader.read_joints(set), reader.read_weights(set)) else { break };
        for ((inf, j), wt) in influences.iter_mut().zip(j.into_u16()).zip(wt.into_f32()) {
            inf.extend(j.iter().zip(wt.iter()).filter(|(_, &w)| w > 0.0).map(|(&b, &w)| (b, w)));
        }
    }
    if influences.iter().all(Vec::is_empty) {
        return Err(invalid("the mesh has a skin but no JOINTS_0/WEIGHTS_0 attributes".into()));
    }

    // Skeleton from the skin's joints and the node hierarchy.
    let joints: Vec<gltf::Node> = skin.joints().collect();
    let mut parent_of: BTreeMap<usize, usize> = BTreeMap::new();
    for n in doc.nodes() {
        for c in n.children() {
            parent_of.insert(c.index(), n.index());
        }
    }
    let world = |mut idx: usize| {
        let mut m = Matrix4::<f64>::identity();
        loop {
            let cols = doc.nodes().nth(idx).expect("node").transform().matrix();
            let local = Matrix4::from_iterator(cols.iter().flatten().map(|&x| x as f64));
            m = local * m;
            match parent_of.get(&idx) {
                Some(&p) => idx = p,
                None => return m,
            }
        }
    };
    let joint_slot: BTreeMap<usize, usize> = joints.iter().enumerate().map(|(j, n)| (n.index(), j)).collect();
    let extras: Option<MeshExtras> = mesh.extras().as_ref().and_then(|r| serde_json::from_str(r.get()).ok());
    let synth = extras.as_ref().and_then(|e| e.synthgen.as_ref());
    let mut bones = Vec::with_capacity(joints.len());
    for n in &joints {
        let m = world(n.index());
        let iso = isometry_of(&m).ok_or_else(|| invalid(format!("joint {:?} has a scaled or sheared rest transform", n.name())))?;
        let mut up = parent_of.get(&n.index()).copied();
        while let Some(p) = up.filter(|p| !joint_slot.contains_key(p)) {
            up = parent_of.get(&p).copied();
        }
        let name = n.name().unwrap_or("").to_string();
        bones.push(Bone {
            name: canonical_bone_name(&name),
            parent: up.map(|p| joint_slot[&p]),
            head: iso.translation.vector,
            tail: iso.translation.vector,
            frame: iso.rotation,
        });
    }
    set_tails(&mut bones, synth.and_then(|s| s.bone_tails.as_deref()));
    let skeleton = Skeleton { bones };

    let (welded, remap) = weld_by_position(&raw_positions, &raw_tris, WELD_TOLERANCE);
    let welded_n = welded.positions.len();
    let mut welded_influences: Vec<Vec<(u16, f32)>> = vec![Vec::new(); welded_n];
    for (i, inf) in influences.into_iter().enumerate() {
        let slot = &mut welded_influences[remap[i] as usize];
        if slot.is_empty() {
            *slot = inf;
        }
    }
    let side = side.given.or(synth.and_then(|s| s.side)).or_else(|| side_from_name(path)).or(side.unsaid).ok_or_else(|| {
        invalid("cannot tell which hand this is: set extras.synthgen.side on the mesh, or put `left` or `right` in the file name".into())
    })?;

    let shape_targets = read_targets(&primitive, buffers, extras.as_ref(), &remap, welded_n, skeleton.bones.len());
    let corner_uvs = raw_tris.iter().map(|t| t.map(|v| raw_uvs[v as usize])).collect();
    super::validate::assemble(
        path,
        side,
        welded,
        corner_uvs,
        welded_influences,
        skeleton,
        synth.and_then(|s| s.keypoints.clone()),
        shape_targets,
        doc.as_json().asset.copyright.clone().unwrap_or_default(),
        joint_map,
    )
}

fn read_targets(
    primitive: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    extras: Option<&MeshExtras>,
    remap: &[u32],
    welded_n: usize,
    bone_count: usize,
) -> Vec<ShapeTarget> {
    let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let names = extras.map(|e| e.target_names.clone()).unwrap_or_default();
    let head_offsets = extras.and_then(|e| e.synthgen.as_ref()).and_then(|s| s.head_offsets.clone()).unwrap_or_default();
    reader
        .read_morph_targets()
        .enumerate()
        .map(|(k, (pos, _, _))| {
            let mut vertex_offsets = vec![[0f32; 3]; welded_n];
            if let Some(pos) = pos {
                for (i, d) in pos.enumerate() {
                    vertex_offsets[remap[i] as usize] = d;
                }
            }
            ShapeTarget {
                name: names.get(k).cloned().unwrap_or_else(|| format!("target{k}")),
                vertex_offsets,
                head_offsets: head_offsets.get(k).cloned().unwrap_or_else(|| vec![[0.0; 3]; bone_count]),
            }
        })
        .collect()
}

/// A rigid transform from a 4×4 matrix, or `None` if it scales or shears.
fn isometry_of(m: &Matrix4<f64>) -> Option<Isometry3<f64>> {
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    if (r.transpose() * r - nalgebra::Matrix3::identity()).abs().max() > 1e-4 || r.determinant() < 0.0 {
        return None;
    }
    let rot = UnitQuaternion::from_matrix(&r);
    Some(Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot))
}

/// Tails from the file when it has them, else the first child's head, else
/// the head extended along the bone's y axis by the parent's length.
fn set_tails(bones: &mut [Bone], tails: Option<&[[f64; 3]]>) {
    if let Some(t) = tails.filter(|t| t.len() == bones.len()) {
        for (b, t) in bones.iter_mut().zip(t) {
            b.tail = Vector3::from(*t);
        }
        return;
    }
    for j in 0..bones.len() {
        let child = (0..bones.len()).find(|&c| bones[c].parent == Some(j));
        bones[j].tail = match child {
            Some(c) => bones[c].head,
            None => {
                let len = bones[j].parent.map_or(0.02, |p| (bones[j].head - bones[p].head).norm().max(1e-3));
                bones[j].head + bones[j].frame * (Vector3::y() * len)
            }
        };
    }
}

/// Strips a side suffix (`.L`, `.R`, `_l`, `_r`, …) so the name matches [`super::BONE_NAMES`].
fn canonical_bone_name(name: &str) -> String {
    for suffix in [".L", ".R", "_L", "_R", ".l", ".r", "_l", "_r"] {
        if let Some(stem) = name.strip_suffix(suffix) {
            return stem.to_string();
        }
    }
    name.to_string()
}

fn side_from_name(path: &Path) -> Option<HandSide> {
    let name = path.file_name()?.to_str()?.to_ascii_lowercase();
    match (name.contains("left"), name.contains("right")) {
        (true, false) => Some(HandSide::Left),
        (false, true) => Some(HandSide::Right),
        _ => None,
    }
}

/// Keypoint positions of an unposed asset (bone heads and tip vertices).
pub fn rest_keypoints(asset: &HandAsset) -> [[f32; 3]; 21] {
    asset.keypoints.map(|k| match k {
        Keypoint::BoneHead(b) => {
            let p = Point3::from(asset.skeleton.bones[b].head);
            [p.x as f32, p.y as f32, p.z as f32]
        }
        Keypoint::Vertex(v) => asset.mesh.positions[v as usize],
    })
}
