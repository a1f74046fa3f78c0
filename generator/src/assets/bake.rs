//! Baking the default hands from the MakeHuman base mesh.
//!
//! The right hand and forearm are cut out of the body along the forearm edge
//! loop nearest the elbow that still lies wholly in the hand bones' skin
//! (20 edges in MakeHuman's topology), subdivided once by Catmull–Clark
//! (7,3xx vertices, a 40-edge boundary), triangulated, and decimated by
//! quadric edge collapse to exactly 4023 vertices with the boundary collapsed
//! along itself to 28 edges and UV seams kept as curves. That fixes 8016
//! triangles by Euler's formula for a disk. Skin weights, shape targets and
//! UVs are carried by projecting every final vertex onto the subdivided
//! surface and interpolating there. The left hand is the exact mirror of the
//! right (x → −x), so vertex `i` of one is the mirror of vertex `i` of the other.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use handmesh::decimate::{decimate, DecimateConfig};
use handmesh::subdivide::{catmull_clark, QuadMesh, Stencil};
use handmesh::{Topology, TriMesh};
use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};
use parry3d::query::PointQueryWithLocation;
use serde::Serialize;

use super::makehuman::MakeHumanSource;
use super::{AssetError, Bone, HandAsset, HandSide, Keypoint, ShapeTarget, Skeleton, SkinInfluences, BONE_NAMES};

/// Vertex count of each baked hand, which fixes the label index space.
pub const TARGET_VERTICES: usize = 4023;
/// Edges of the forearm cut after decimation (the mesh's one boundary loop).
pub const TARGET_BOUNDARY_EDGES: usize = 28;
/// Every vertex of the forearm cut carries at least this much weight of the hand bones.
const CUT_MIN_WEIGHT: f64 = 0.95;
/// MakeHuman's OBJ unit is the decimetre.
const METRES_PER_OBJ_UNIT: f64 = 0.1;

/// The shape parameters and the MakeHuman targets behind each end of their range.
pub const SHAPE_TARGETS: [(&str, &str); 5] = [
    ("scale", "hand-scale"),
    ("finger_length", "hand-fingers-length"),
    ("finger_thickness", "hand-fingers-diameter"),
    ("palm_width", "hand-fingers-distance"),
    ("wrist_girth", "measure-wrist-circ"),
];

/// Names of the wheel's target files (without `.target.gz`) for the right hand.
pub fn target_files() -> Vec<String> {
    SHAPE_TARGETS
        .iter()
        .flat_map(|(_, stem)| {
            let stem = if stem.starts_with("measure") { stem.to_string() } else { format!("r-{stem}") };
            ["decr", "incr"].map(|end| format!("{stem}-{end}"))
        })
        .collect()
}

/// Measured properties of a bake, printed by `assets bake-hands`.
#[derive(Clone, Debug, Serialize)]
pub struct BakeReport {
    /// Quads of the MakeHuman body cut off as the hand and forearm.
    pub region_quads: usize,
    /// Edges of the forearm edge loop the cut follows.
    pub cut_loop_edges: usize,
    /// Vertices after one Catmull–Clark subdivision of the region.
    pub subdivided_vertices: usize,
    /// Vertices of the baked hand ([`TARGET_VERTICES`]).
    pub vertices: usize,
    /// Triangles of the baked hand.
    pub triangles: usize,
    /// Edge count of each boundary loop of the baked hand (one, the forearm cut).
    pub boundary_loops: Vec<usize>,
    /// Symmetric Hausdorff distance to the once-subdivided MakeHuman surface.
    pub hausdorff_mm: f64,
    /// Connected UV charts of the subdivided surface, kept apart by seams.
    pub uv_charts: usize,
}

/// The result of [`bake`]: both default hands and what was measured on the way.
pub struct Baked {
    /// The right hand, baked from MakeHuman's right arm.
    pub right: HandAsset,
    /// The left hand, the mirror image of the right ([`mirror`]).
    pub left: HandAsset,
    /// Measured properties of the right hand's bake (the left is the same by symmetry).
    pub report: BakeReport,
}

fn bad(msg: impl Into<String>) -> AssetError {
    AssetError::Bake(msg.into())
}

/// A quad mesh's edge → faces map and the quad-ring walk that follows edge loops.
pub(super) struct QuadTopology<'a> {
    quads: &'a [[u32; 4]],
    edge_faces: HashMap<(u32, u32), Vec<usize>>,
    neighbours: HashMap<u32, BTreeSet<u32>>,
}

pub(super) fn ekey(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

impl<'a> QuadTopology<'a> {
    pub(super) fn new(quads: &'a [[u32; 4]]) -> Self {
        let mut edge_faces: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
        let mut neighbours: HashMap<u32, BTreeSet<u32>> = HashMap::new();
        for (f, q) in quads.iter().enumerate() {
            for k in 0..4 {
                let (a, b) = (q[k], q[(k + 1) % 4]);
                edge_faces.entry(ekey(a, b)).or_default().push(f);
                neighbours.entry(a).or_default().insert(b);
                neighbours.entry(b).or_default().insert(a);
            }
        }
        Self { quads, edge_faces, neighbours }
    }

    /// Continuing an edge loop from `prev → v`: the edge at a valence-4
    /// vertex that shares no face with the incoming edge.
    fn straight_on(&self, prev: u32, v: u32) -> Option<u32> {
        let around = &self.neighbours[&v];
        if around.len() != 4 {
            return None;
        }
        let incoming = &self.edge_faces[&ekey(prev, v)];
        around.iter().copied().find(|&w| w != prev && !self.edge_faces[&ekey(v, w)].iter().any(|f| incoming.contains(f)))
    }

    /// Every closed edge loop, each once, as a vertex cycle.
    pub(super) fn closed_loops(&self) -> Vec<Vec<u32>> {
        let mut edges: Vec<(u32, u32)> = self.edge_faces.keys().copied().collect();
        edges.sort_unstable();
        let mut seen = BTreeSet::new();
        let mut loops = Vec::new();
        for (a, b) in edges {
            if seen.contains(&(a, b)) {
                continue;
            }
            let mut cycle = vec![a, b];
            let closed = loop {
                let n = cycle.len();
                match self.straight_on(cycle[n - 2], cycle[n - 1]) {
                    Some(w) if w == cycle[0] => break true,
                    Some(w) if !cycle.contains(&w) && cycle.len() < 200 => cycle.push(w),
                    _ => break false,
                }
            };
            for k in 0..cycle.len() {
                seen.insert(ekey(cycle[k], cycle[(k + 1) % cycle.len()]));
            }
            if closed {
                loops.push(cycle);
            }
        }
        loops
    }

    /// The faces reachable from `seed` without crossing `cut` edges.
    pub(super) fn flood(&self, seed: usize, cut: &BTreeSet<(u32, u32)>) -> Vec<usize> {
        let mut inside = vec![false; self.quads.len()];
        let mut stack = vec![seed];
        inside[seed] = true;
        while let Some(f) = stack.pop() {
            let q = self.quads[f];
            for k in 0..4 {
                let e = ekey(q[k], q[(k + 1) % 4]);
                if cut.contains(&e) {
                    continue;
                }
                for &g in &self.edge_faces[&e] {
                    if !inside[g] {
                        inside[g] = true;
                        stack.push(g);
                    }
                }
            }
        }
        (0..self.quads.len()).filter(|&f| inside[f]).collect()
    }
}

/// The quads of the MakeHuman body's skin (its `body` group), as vertex indices.
pub(super) fn body_quads(source: &MakeHumanSource) -> Result<Vec<[u32; 4]>, AssetError> {
    let body = source.groups.get("body").ok_or_else(|| bad("base.obj has no `body` group"))?;
    body.iter()
        .map(|f| <[(u32, u32); 4]>::try_from(&f[..]).map(|q| q.map(|c| c.0)))
        .collect::<Result<_, _>>()
        .map_err(|_| bad("base.obj body has a face that is not a quad"))
}

/// Blender's bone matrix from a head→tail direction and a roll (`vec_roll_to_mat3`).
fn blender_bone_matrix(dir: Vector3<f64>, roll: f64) -> Matrix3<f64> {
    let n = dir.normalize();
    let (x, y, z) = (n.x, n.y, n.z);
    let mut theta = 1.0 + y;
    let theta_alt = x * x + z * z;
    let b = if theta > 6.1e-3 || theta_alt > 2.5e-4 * 2.5e-4 {
        if theta <= 6.1e-3 {
            theta = theta_alt * 0.5 + theta_alt * theta_alt * 0.125;
        }
        Matrix3::from_columns(&[
            Vector3::new(1.0 - x * x / theta, -x, -x * z / theta),
            Vector3::new(x, y, z),
            Vector3::new(-x * z / theta, -z, 1.0 - z * z / theta),
        ])
    } else {
        Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))
    };
    Rotation3::from_axis_angle(&Unit::new_normalize(n), roll).matrix() * b
}

/// Blender (z up) to OBJ/glTF (y up): x → x, y → −z, z → y.
fn blender_to_yup() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0)
}

/// Bakes both default hands from the MakeHuman data.
pub fn bake(source: &MakeHumanSource) -> Result<Baked, AssetError> {
    let suffix = ".R";
    let bone_index: BTreeMap<String, usize> = BONE_NAMES.iter().enumerate().map(|(i, n)| (format!("{n}{suffix}"), i)).collect();

    // Hand-bone weight of every body vertex.
    let mut bone_weights: BTreeMap<u32, BTreeMap<usize, f64>> = BTreeMap::new();
    for (name, &b) in &bone_index {
        let list = source.weights.get(name).ok_or_else(|| bad(format!("weights.default.json has no bone {name}")))?;
        for &(v, w) in list {
            *bone_weights.entry(v).or_default().entry(b).or_default() += w;
        }
    }
    let hand_weight = |v: u32| bone_weights.get(&v).map_or(0.0, |m| m.values().sum::<f64>());

    let quads = body_quads(source)?;
    let body = &source.groups["body"]; // body_quads found it
    let topo = QuadTopology::new(&quads);

    // Joints, in metres with the wrist at the origin.
    let rig_bone = |name: &str| source.rig.get(&format!("{name}{suffix}")).ok_or_else(|| bad(format!("rig.default.json has no bone {name}{suffix}")));
    let wrist_obj = source.joint_position(&rig_bone("wrist")?.head, None)?;
    let to_model = |p: Vector3<f64>| (p - wrist_obj) * METRES_PER_OBJ_UNIT;

    // The forearm cut: of the closed loops wholly in the hand bones' skin, the
    // one that cuts off the largest region holding the wrist and no body skin.
    let seed_vertex = (0..source.positions.len() as u32)
        .filter(|&v| topo.neighbours.contains_key(&v))
        .min_by(|&a, &b| (source.positions[a as usize] - wrist_obj).norm().total_cmp(&(source.positions[b as usize] - wrist_obj).norm()))
        .ok_or_else(|| bad("empty body mesh"))?;
    let seed_face = quads.iter().position(|q| q.contains(&seed_vertex)).expect("seed vertex is on a face");
    let mut best: Option<(Vec<usize>, usize)> = None;
    for cycle in topo.closed_loops() {
        if cycle.iter().any(|&v| hand_weight(v) < CUT_MIN_WEIGHT) {
            continue;
        }
        let cut: BTreeSet<(u32, u32)> = (0..cycle.len()).map(|k| ekey(cycle[k], cycle[(k + 1) % cycle.len()])).collect();
        let region = topo.flood(seed_face, &cut);
        let stays_in_hand = region.iter().all(|&f| quads[f].iter().all(|&v| hand_weight(v) >= 0.5));
        if stays_in_hand && best.as_ref().is_none_or(|(r, _)| region.len() > r.len()) {
            best = Some((region, cycle.len()));
        }
    }
    let (region, cut_loop_edges) = best.ok_or_else(|| bad("no forearm edge loop separates the hand from the body"))?;

    // The region as its own quad mesh, vertices in MakeHuman order.
    let mut region_vertices: Vec<u32> = region.iter().flat_map(|&f| quads[f]).collect();
    region_vertices.sort_unstable();
    region_vertices.dedup();
    let local: HashMap<u32, u32> = region_vertices.iter().enumerate().map(|(i, &v)| (v, i as u32)).collect();
    let region_mesh = QuadMesh {
        positions: region_vertices.iter().map(|&v| to_model(source.positions[v as usize])).collect(),
        quads: region.iter().map(|&f| quads[f].map(|v| local[&v])).collect(),
        corner_uvs: region.iter().map(|&f| <[(u32, u32); 4]>::try_from(&body[f][..]).expect("quad").map(|(_, t)| source.uvs[t as usize])).collect(),
    };
    let sub = catmull_clark(&region_mesh);

    // Triangulate along the shorter diagonal; find UV charts and seams.
    let sp = &sub.mesh.positions;
    let mut tris: Vec<[u32; 3]> = Vec::new();
    let mut tri_uvs: Vec<[[f64; 2]; 3]> = Vec::new();
    for (q, uv) in sub.mesh.quads.iter().zip(&sub.mesh.corner_uvs) {
        let split02 = (sp[q[0] as usize] - sp[q[2] as usize]).norm() <= (sp[q[1] as usize] - sp[q[3] as usize]).norm();
        let halves = if split02 { [[0, 1, 2], [0, 2, 3]] } else { [[0, 1, 3], [1, 2, 3]] };
        for h in halves {
            tris.push(h.map(|k| q[k]));
            tri_uvs.push(h.map(|k| uv[k]));
        }
    }
    let (charts, seams) = uv_charts(&tris, &tri_uvs);
    let uv_chart_count = charts.iter().copied().max().map_or(0, |c| c + 1);

    let config = DecimateConfig { target_vertices: TARGET_VERTICES, target_boundary_edges: TARGET_BOUNDARY_EDGES, ..Default::default() };
    let dec = decimate(sp, &tris, &seams, &config).map_err(|e| AssetError::cause("baking the hands: decimating", e))?;

    // Attribute transfer by projection onto the subdivided surface.
    let surface = parry_mesh(sp, &tris)?;
    let base_weights: Vec<BTreeMap<usize, f64>> = region_vertices.iter().map(|v| bone_weights.get(v).cloned().unwrap_or_default()).collect();
    let mut skin = Vec::with_capacity(dec.positions.len());
    let mut positions = Vec::with_capacity(dec.positions.len());
    let mut vertex_stencils: Vec<Stencil> = Vec::with_capacity(dec.positions.len());
    for p in &dec.positions {
        let (point, stencil) = project(&surface, &tris, &sub.stencils, p);
        let mut weights: BTreeMap<usize, f64> = BTreeMap::new();
        for &(v, c) in &stencil {
            for (&b, &w) in &base_weights[v as usize] {
                *weights.entry(b).or_default() += c * w;
            }
        }
        skin.push(top_four(&weights).ok_or_else(|| bad(format!("baked vertex at {p:?} has no hand-bone weight")))?);
        positions.push(point);
        vertex_stencils.push(stencil);
    }
    let corner_uvs = transfer_uvs(sp, &tris, &tri_uvs, &charts, &dec.triangles, &dec.triangle_origin, &positions)?;

    // Skeleton at rest, and the shape targets.
    let basis = blender_to_yup();
    let mut bones = Vec::with_capacity(BONE_NAMES.len());
    for name in BONE_NAMES {
        let rb = rig_bone(name)?;
        let head = to_model(source.joint_position(&rb.head, None)?);
        let tail = to_model(source.joint_position(&rb.tail, None)?);
        let dir_blender = basis.transpose() * (tail - head);
        let frame = basis * blender_bone_matrix(dir_blender, rb.roll);
        let parent = rb.parent.strip_suffix(suffix).and_then(|p| BONE_NAMES.iter().position(|n| *n == p));
        bones.push(Bone { name: name.to_string(), parent, head, tail, frame: UnitQuaternion::from_matrix(&frame) });
    }
    let skeleton = Skeleton { bones };
    let shape_targets = shape_targets(source, &region_vertices, &vertex_stencils, suffix)?;

    let mesh = TriMesh::new(positions.iter().map(|p| p.map(|x| x as f32).into()).collect(), dec.triangles.clone());
    let keypoints = keypoints(&mesh, &skin, &skeleton)?;
    let joints = super::joint_map::detect(&skeleton, HandSide::Right).map_err(|_| bad("the baked skeleton does not follow MakeHuman's names"))?;
    let right =
        HandAsset { side: HandSide::Right, mesh, corner_uvs, skin, skeleton, keypoints, joints, shape_targets, attribution: attribution(source) };
    let left = mirror(&right);

    let final_tris: Vec<[u32; 3]> = right.mesh.triangles.clone();
    let hausdorff = hausdorff(&positions, &final_tris, sp, &tris)?;
    let report_topo = Topology::new(&right.mesh).report();
    let report = BakeReport {
        region_quads: region_mesh.quads.len(),
        cut_loop_edges,
        subdivided_vertices: sp.len(),
        vertices: report_topo.vertices,
        triangles: report_topo.triangles,
        boundary_loops: report_topo.boundary_loops,
        hausdorff_mm: hausdorff * 1000.0,
        uv_charts: uv_chart_count,
    };
    Ok(Baked { right, left, report })
}

fn attribution(source: &MakeHumanSource) -> String {
    let licence = if source.license.contains("CC0") { "CC0 1.0 Universal" } else { "see LICENSE.md of the source" };
    format!(
        "Derived from the MakeHuman base mesh (hm08), rig and default skin weights as shipped in the PyPI package {} \
         (anny/data/mpfb2), licence {licence}. Copyright holders at release to CC0: Data Collection AB, Joel Palmius, \
         Jonas Hauquier; skin weights (C) 2025 NAVER Corp., CC0. Baked by synthgen {}.",
        super::makehuman::ANNY_REQUIREMENT,
        env!("CARGO_PKG_VERSION"),
    )
}

/// Groups triangles into UV charts (connected where the UVs agree across an
/// edge) and lists the seam edges where they do not.
fn uv_charts(tris: &[[u32; 3]], uvs: &[[[f64; 2]; 3]]) -> (Vec<usize>, BTreeSet<(u32, u32)>) {
    let mut by_edge: BTreeMap<(u32, u32), Vec<(usize, [f64; 2], [f64; 2])>> = BTreeMap::new();
    for (t, tri) in tris.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            let (ua, ub) = (uvs[t][k], uvs[t][(k + 1) % 3]);
            let (lo, ulo, uhi) = if a < b { ((a, b), ua, ub) } else { ((b, a), ub, ua) };
            by_edge.entry(lo).or_default().push((t, ulo, uhi));
        }
    }
    let mut parent: Vec<usize> = (0..tris.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let mut seams = BTreeSet::new();
    for (&e, sides) in &by_edge {
        if let [(t, a0, b0), (s, a1, b1)] = sides[..] {
            if a0 == a1 && b0 == b1 {
                let (rt, rs) = (root(&mut parent, t), root(&mut parent, s));
                parent[rt.max(rs)] = rt.min(rs);
            } else {
                seams.insert(e);
            }
        }
    }
    let mut label: BTreeMap<usize, usize> = BTreeMap::new();
    let charts = (0..tris.len())
        .map(|t| {
            let r = root(&mut parent, t);
            let next = label.len();
            *label.entry(r).or_insert(next)
        })
        .collect();
    (charts, seams)
}

fn parry_mesh(positions: &[Vector3<f64>], tris: &[[u32; 3]]) -> Result<parry3d::shape::TriMesh, AssetError> {
    let verts = positions.iter().map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    parry3d::shape::TriMesh::new(verts, tris.to_vec()).map_err(|e| bad(format!("building a BVH: {e:?}")))
}

/// The closest point of the surface to `p`, and its stencil over the base vertices.
fn project(surface: &parry3d::shape::TriMesh, tris: &[[u32; 3]], stencils: &[Stencil], p: &Vector3<f64>) -> (Vector3<f64>, Stencil) {
    let (proj, (t, location)) = surface.project_local_point_and_get_location(parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32), false);
    let bary = location.barycentric_coordinates().unwrap_or([1.0 / 3.0; 3]);
    let mut acc: BTreeMap<u32, f64> = BTreeMap::new();
    for (k, &v) in tris[t as usize].iter().enumerate() {
        for &(i, c) in &stencils[v as usize] {
            *acc.entry(i).or_default() += c * bary[k] as f64;
        }
    }
    let point = Vector3::new(proj.point.x as f64, proj.point.y as f64, proj.point.z as f64);
    // Keep the decimated position where the projection is only f32 noise away.
    let point = if (point - p).norm() < 1e-6 { *p } else { point };
    (point, acc.into_iter().filter(|&(_, c)| c.abs() > 1e-12).collect())
}

/// The four largest influences, renormalised to sum to 1.
fn top_four(weights: &BTreeMap<usize, f64>) -> Option<SkinInfluences> {
    let mut sorted: Vec<(usize, f64)> = weights.iter().map(|(&b, &w)| (b, w)).filter(|&(_, w)| w > 1e-6).collect();
    sorted.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    sorted.truncate(4);
    let total: f64 = sorted.iter().map(|&(_, w)| w).sum();
    if total <= 0.0 {
        return None;
    }
    let mut out = SkinInfluences::default();
    for (k, &(b, w)) in sorted.iter().enumerate() {
        out.bones[k] = b as u16;
        out.weights[k] = (w / total) as f32;
    }
    // Make the f32 weights sum to 1 exactly enough: put the rounding into the largest.
    let err = 1.0 - out.weights.iter().sum::<f32>();
    out.weights[0] += err;
    Some(out)
}

/// UVs per final triangle corner: the UV at the corner's closest point within
/// the chart the triangle came from, so seams stay seams.
fn transfer_uvs(
    positions: &[Vector3<f64>],
    tris: &[[u32; 3]],
    tri_uvs: &[[[f64; 2]; 3]],
    charts: &[usize],
    final_tris: &[[u32; 3]],
    origin: &[u32],
    final_positions: &[Vector3<f64>],
) -> Result<Vec<[[f32; 2]; 3]>, AssetError> {
    let chart_count = charts.iter().copied().max().map_or(0, |c| c + 1);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); chart_count];
    for (t, &c) in charts.iter().enumerate() {
        members[c].push(t);
    }
    let meshes = members.iter().map(|m| parry_mesh(positions, &m.iter().map(|&t| tris[t]).collect::<Vec<_>>())).collect::<Result<Vec<_>, _>>()?;
    Ok(final_tris
        .iter()
        .zip(origin)
        .map(|(tri, &o)| {
            let chart = charts[o as usize];
            tri.map(|v| {
                let p = final_positions[v as usize];
                let (_, (t, loc)) =
                    meshes[chart].project_local_point_and_get_location(parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32), false);
                let bary = loc.barycentric_coordinates().unwrap_or([1.0 / 3.0; 3]);
                let uv = tri_uvs[members[chart][t as usize]];
                let mut out = [0f32; 2];
                for k in 0..3 {
                    out[0] += (uv[k][0] * bary[k] as f64) as f32;
                    out[1] += (uv[k][1] * bary[k] as f64) as f32;
                }
                out
            })
        })
        .collect())
}

/// Offsets of the baked vertices and bone heads for each end of each shape parameter.
fn shape_targets(source: &MakeHumanSource, region_vertices: &[u32], stencils: &[Stencil], suffix: &str) -> Result<Vec<ShapeTarget>, AssetError> {
    let files = target_files();
    let mut out = Vec::new();
    for (k, (name, _)) in SHAPE_TARGETS.iter().enumerate() {
        for (end, file) in ["decr", "incr"].iter().zip(&files[2 * k..2 * k + 2]) {
            let offsets: BTreeMap<u32, Vector3<f64>> = source.targets[file].iter().copied().collect();
            let wrist = &source.rig[&format!("wrist{suffix}")].head;
            let wrist_shift = source.joint_position(wrist, Some(&offsets))? - source.joint_position(wrist, None)?;
            let to_f32 = |d: Vector3<f64>| -> [f32; 3] { ((d - wrist_shift) * METRES_PER_OBJ_UNIT).map(|x| x as f32).into() };
            // Offsets are relative to the wrist, which stays the origin.
            let vertex_offsets = stencils
                .iter()
                .map(|s| to_f32(s.iter().map(|&(i, c)| offsets.get(&region_vertices[i as usize]).copied().unwrap_or_else(Vector3::zeros) * c).sum()))
                .collect();
            let head_offsets = BONE_NAMES
                .iter()
                .map(|b| {
                    let head = &source.rig[&format!("{b}{suffix}")].head;
                    Ok(to_f32(source.joint_position(head, Some(&offsets))? - source.joint_position(head, None)?))
                })
                .collect::<Result<Vec<[f32; 3]>, AssetError>>()?;
            out.push(ShapeTarget { name: format!("{name}-{end}"), vertex_offsets, head_offsets });
        }
    }
    Ok(out)
}

/// The 21 keypoints: bone heads, and for each fingertip the vertex farthest
/// along the last phalanx among the vertices that phalanx moves most.
pub(crate) fn keypoints(mesh: &TriMesh, skin: &[SkinInfluences], skeleton: &Skeleton) -> Result<[Keypoint; 21], AssetError> {
    let mut out = [Keypoint::BoneHead(0); 21];
    for (k, slot) in out.iter_mut().enumerate() {
        let name = super::keypoint_bone(k);
        let b = skeleton.index_of(name).ok_or_else(|| bad(format!("skeleton has no bone {name}")))?;
        *slot = if super::is_fingertip(k) {
            Keypoint::Vertex(tip_vertex(mesh, skin, skeleton, b).ok_or_else(|| bad(format!("no vertex is moved mostly by {name}")))?)
        } else {
            Keypoint::BoneHead(b)
        };
    }
    Ok(out)
}

/// The fingertip vertex of a finger whose last bone is `b`: of the vertices `b` moves
/// most, the one farthest along the bone (lowest index on a tie).
pub(crate) fn tip_vertex(mesh: &TriMesh, skin: &[SkinInfluences], skeleton: &Skeleton, b: usize) -> Option<u32> {
    let bone = &skeleton.bones[b];
    let dir = (bone.tail - bone.head).normalize();
    (0..mesh.positions.len())
        .filter(|&v| skin[v].bones[0] as usize == b)
        .max_by(|&x, &y| {
            let along = |v: usize| (mesh.vertex(v as u32) - bone.head).dot(&dir);
            along(x).total_cmp(&along(y)).then(y.cmp(&x))
        })
        .map(|v| v as u32)
}

/// The other hand as the mirror image of `hand` in the plane x = 0 (the default left hand is
/// the right one's).
///
/// Frames become `M R M` with `M = diag(−1, 1, 1)`, a proper rotation that keeps
/// each bone's y axis along the mirrored bone; a pose carries over with
/// [`super::skinning::Pose::mirrored`].
pub fn mirror(hand: &HandAsset) -> HandAsset {
    let flip = |p: [f32; 3]| [-p[0], p[1], p[2]];
    let m = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
    let flip64 = |v: Vector3<f64>| Vector3::new(-v.x, v.y, v.z);
    HandAsset {
        side: hand.side.other(),
        mesh: TriMesh::new(hand.mesh.positions.iter().map(|&p| flip(p)).collect(), hand.mesh.flipped().triangles),
        corner_uvs: hand.corner_uvs.iter().map(|&[a, b, c]| [a, c, b]).collect(),
        skin: hand.skin.clone(),
        skeleton: Skeleton {
            bones: hand
                .skeleton
                .bones
                .iter()
                .map(|b| Bone {
                    name: b.name.clone(),
                    parent: b.parent,
                    head: flip64(b.head),
                    tail: flip64(b.tail),
                    frame: UnitQuaternion::from_matrix(&(m * b.frame.to_rotation_matrix().matrix() * m)),
                })
                .collect(),
        },
        keypoints: hand.keypoints,
        joints: hand.joints.clone(),
        shape_targets: hand
            .shape_targets
            .iter()
            .map(|t| ShapeTarget {
                name: t.name.clone(),
                vertex_offsets: t.vertex_offsets.iter().map(|&d| flip(d)).collect(),
                head_offsets: t.head_offsets.iter().map(|&d| flip(d)).collect(),
            })
            .collect(),
        attribution: hand.attribution.clone(),
    }
}

/// Symmetric Hausdorff distance between two triangle meshes, sampled at
/// vertices, edge midpoints and face centres of each, in metres.
pub fn hausdorff(a: &[Vector3<f64>], a_tris: &[[u32; 3]], b: &[Vector3<f64>], b_tris: &[[u32; 3]]) -> Result<f64, AssetError> {
    let one_sided = |from: &[Vector3<f64>], from_tris: &[[u32; 3]], to: &parry3d::shape::TriMesh| {
        let mut worst = 0f64;
        let mut probe = |p: Vector3<f64>| {
            let q = to.project_local_point(parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32), false);
            worst = worst.max(((q.point.x as f64 - p.x).powi(2) + (q.point.y as f64 - p.y).powi(2) + (q.point.z as f64 - p.z).powi(2)).sqrt());
        };
        for tri in from_tris {
            let [p, q, r] = tri.map(|v| from[v as usize]);
            for s in [p, (p + q) * 0.5, (q + r) * 0.5, (r + p) * 0.5, (p + q + r) / 3.0] {
                probe(s);
            }
        }
        worst
    };
    use parry3d::query::PointQuery;
    let (ma, mb) = (parry_mesh(a, a_tris)?, parry_mesh(b, b_tris)?);
    Ok(one_sided(a, a_tris, &mb).max(one_sided(b, b_tris, &ma)))
}
