//! Which vertices and keypoints a camera sees: ray casts from the camera
//! centre against both hand meshes.
//!
//! # Why a per-camera image grid instead of a BVH
//!
//! Every ray of one camera starts at the same point, its optical centre. A
//! triangle can only block a ray whose pixel lies inside the triangle's
//! projection, so binning the triangles by the image tiles their projection
//! covers is an exact broad phase for exactly these rays: each ray is tested
//! against the few triangles of its tile (the depth complexity there, about
//! 5–20), with no tree to descend. Building the grid is one pass over the
//! triangles, cheaper than building a BVH of posed meshes every frame (which
//! is what a general BVH would need, the meshes deform). The narrow phase is a
//! plain Möller–Trumbore ray–triangle test in the camera frame.
//!
//! Projections of a triangle's corners bound its image exactly for a pinhole
//! camera; for a fisheye the edges bow slightly, covered by a margin of a few
//! percent of the triangle's extent plus one pixel. A triangle with some but
//! not all corners imaged (crossing a pinhole camera's plane or a fisheye's
//! circle) is tested against every ray; one with no imaged corner is outside
//! the field of view (the triangles are millimetres wide) and blocks nothing.
//!
//! # What visible means
//!
//! * A **vertex** is visible when it projects into the image and the segment
//!   from the camera centre to it crosses no triangle of either hand other
//!   than the vertex's own one-ring, up to [`OCCLUSION_EPSILON`] before the
//!   vertex (so a surface grazing the ray right at the vertex does not hide it).
//! * A **keypoint** that is a joint centre lies inside its hand, so the ray to
//!   it must cross the skin once to enter the finger or palm around it. It is
//!   visible when it projects into the image and the ray crosses the surfaces
//!   exactly once (anything else in between adds an entry and an exit).
//!   Fingertip keypoints are surface vertices and follow the vertex rule.

use nalgebra::{Isometry3, Point2, Point3};

use crate::rig::{project, Camera, CameraModel};

/// How far (m) in front of a vertex a surface must be to hide it.
pub const OCCLUSION_EPSILON: f32 = 1e-3;

/// Tile edge of the broad-phase grid, in pixels.
const TILE: f64 = 8.0;

/// One hand as the visibility pass sees it: world vertices and triangles.
pub struct HandGeometry<'a> {
    pub vertices: &'a [[f32; 3]],
    pub triangles: &'a [[u32; 3]],
    /// Triangles around each vertex (CSR), to skip a vertex's own one-ring.
    pub one_ring: &'a OneRing,
}

/// The triangles around each vertex of a mesh, in compressed rows.
#[derive(Clone, Debug, PartialEq)]
pub struct OneRing {
    start: Vec<u32>,
    triangles: Vec<u32>,
}

impl OneRing {
    pub fn new(vertices: usize, triangles: &[[u32; 3]]) -> Self {
        let mut start = vec![0u32; vertices + 1];
        for t in triangles {
            for &v in t {
                start[v as usize + 1] += 1;
            }
        }
        for v in 0..vertices {
            start[v + 1] += start[v];
        }
        let mut fill = start.clone();
        let mut ring = vec![0u32; start[vertices] as usize];
        for (i, t) in triangles.iter().enumerate() {
            for &v in t {
                ring[fill[v as usize] as usize] = i as u32;
                fill[v as usize] += 1;
            }
        }
        OneRing { start, triangles: ring }
    }

    fn of(&self, v: u32) -> &[u32] {
        &self.triangles[self.start[v as usize] as usize..self.start[v as usize + 1] as usize]
    }
}

/// What one camera sees of both hands.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraView {
    /// Pixel of each vertex (rig convention: pixel centres at integers), `None` where the camera model has no image of it.
    pub vertex_pixels: [Vec<Option<Point2<f64>>>; 2],
    pub vertex_visible: [Vec<bool>; 2],
    pub keypoint_pixels: [[Option<Point2<f64>>; 21]; 2],
    pub keypoint_visible: [[bool; 21]; 2],
}

/// A triangle in the camera frame, prepared for the ray test.
#[derive(Clone, Copy)]
struct Prepared {
    v0: [f32; 3],
    e1: [f32; 3],
    e2: [f32; 3],
    /// Hand and triangle index, to skip a vertex's own one-ring.
    hand: u8,
    index: u32,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Prepared {
    /// The ray parameter `t` where `t · dir` (from the camera centre) crosses
    /// the triangle, if it does for some `t > 0`.
    #[inline]
    fn hit(&self, dir: [f32; 3]) -> Option<f32> {
        let p = cross(dir, self.e2);
        let det = dot(self.e1, p);
        if det.abs() < 1e-12 {
            return None;
        }
        let inv = 1.0 / det;
        let s = [-self.v0[0], -self.v0[1], -self.v0[2]];
        let u = dot(s, p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = cross(s, self.e1);
        let v = dot(dir, q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let t = dot(self.e2, q) * inv;
        (t > 0.0).then_some(t)
    }
}

/// The broad-phase grid of one camera: triangles per image tile.
struct Grid {
    cols: usize,
    rows: usize,
    start: Vec<u32>,
    items: Vec<u32>,
    /// Triangles without a bounded image, tested by every ray.
    everywhere: Vec<u32>,
    triangles: Vec<Prepared>,
}

impl Grid {
    fn tile_range(&self, lo: f64, hi: f64, n: usize) -> Option<(usize, usize)> {
        let a = ((lo + 0.5) / TILE).floor();
        let b = ((hi + 0.5) / TILE).floor();
        if b < 0.0 || a >= n as f64 {
            return None;
        }
        Some((a.max(0.0) as usize, (b as usize).min(n - 1)))
    }

    fn build(camera: &Camera, hands: &[HandGeometry; 2], cam_vertices: &[Vec<[f32; 3]>; 2], pixels: &[Vec<Option<Point2<f64>>>; 2]) -> Grid {
        let k = camera.intrinsics();
        let cols = (f64::from(k.width) / TILE).ceil() as usize;
        let rows = (f64::from(k.height) / TILE).ceil() as usize;
        let fisheye = matches!(camera.model(), CameraModel::FisheyeEquidistant { .. });
        let mut grid = Grid { cols, rows, start: vec![0; cols * rows + 1], items: Vec::new(), everywhere: Vec::new(), triangles: Vec::new() };
        // Tile rectangle of every kept triangle, for the two passes of the CSR build.
        let mut rects: Vec<(u32, usize, usize, usize, usize)> = Vec::new();
        for (h, hand) in hands.iter().enumerate() {
            let (cv, px) = (&cam_vertices[h], &pixels[h]);
            for (i, t) in hand.triangles.iter().enumerate() {
                let c = t.map(|v| cv[v as usize]);
                let id = grid.triangles.len() as u32;
                let corners = t.map(|v| px[v as usize]);
                let prepared = Prepared { v0: c[0], e1: sub(c[1], c[0]), e2: sub(c[2], c[0]), hand: h as u8, index: i as u32 };
                match corners {
                    [Some(a), Some(b), Some(d)] => {
                        let (mut x0, mut x1) = (a.x.min(b.x).min(d.x), a.x.max(b.x).max(d.x));
                        let (mut y0, mut y1) = (a.y.min(b.y).min(d.y), a.y.max(b.y).max(d.y));
                        let pad = 1.0 + if fisheye { 0.05 * (x1 - x0).max(y1 - y0) } else { 0.0 };
                        (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
                        let (Some((c0, c1)), Some((r0, r1))) = (grid.tile_range(x0, x1, cols), grid.tile_range(y0, y1, rows)) else {
                            continue; // Projects outside the image: blocks no ray to an image pixel.
                        };
                        grid.triangles.push(prepared);
                        rects.push((id, c0, c1, r0, r1));
                        for r in r0..=r1 {
                            for col in c0..=c1 {
                                grid.start[r * cols + col + 1] += 1;
                            }
                        }
                    }
                    // No corner has an image: the (small) triangle lies outside the field of view.
                    [None, None, None] => {}
                    _ => {
                        grid.triangles.push(prepared);
                        grid.everywhere.push(id);
                    }
                }
            }
        }
        for i in 0..cols * rows {
            grid.start[i + 1] += grid.start[i];
        }
        let mut fill = grid.start.clone();
        grid.items = vec![0; grid.start[cols * rows] as usize];
        for (id, c0, c1, r0, r1) in rects {
            for r in r0..=r1 {
                for col in c0..=c1 {
                    let slot = &mut fill[r * cols + col];
                    grid.items[*slot as usize] = id;
                    *slot += 1;
                }
            }
        }
        grid
    }

    /// Counts (up to `limit`) the crossings of the segment from the camera
    /// centre to `target` (camera frame) that lie more than `epsilon` before
    /// it, ignoring triangles `skip` names.
    fn crossings(&self, pixel: &Point2<f64>, target: [f32; 3], epsilon: f32, limit: usize, skip: impl Fn(&Prepared) -> bool) -> usize {
        let Some((c, _)) = self.tile_range(pixel.x, pixel.x, self.cols) else { return 0 };
        let Some((r, _)) = self.tile_range(pixel.y, pixel.y, self.rows) else { return 0 };
        let tile = r * self.cols + c;
        let cell = &self.items[self.start[tile] as usize..self.start[tile + 1] as usize];
        let length = dot(target, target).sqrt();
        let t_max = 1.0 - epsilon / length;
        let mut count = 0;
        for &id in cell.iter().chain(&self.everywhere) {
            let tri = &self.triangles[id as usize];
            if skip(tri) {
                continue;
            }
            if tri.hit(target).is_some_and(|t| t < t_max) {
                count += 1;
                if count >= limit {
                    break;
                }
            }
        }
        count
    }
}

/// The keypoints of both hands, with which of them are mesh vertices (fingertips).
pub struct Keypoints<'a> {
    pub positions: [&'a [[f32; 3]; 21]; 2],
    /// For each keypoint the mesh vertex it is, if it is one.
    pub vertex: [&'a [Option<u32>; 21]; 2],
}

/// Projects both hands into `camera` and decides what it sees.
pub fn camera_view(camera: &Camera, camera_from_world: &Isometry3<f64>, hands: &[HandGeometry; 2], keypoints: &Keypoints) -> CameraView {
    let k = camera.intrinsics();
    let to_cam = |p: &[f32; 3]| camera_from_world * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let cam_points: [Vec<Point3<f64>>; 2] = std::array::from_fn(|h| hands[h].vertices.iter().map(to_cam).collect());
    let cam_vertices: [Vec<[f32; 3]>; 2] = std::array::from_fn(|h| cam_points[h].iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect());
    let vertex_pixels: [Vec<Option<Point2<f64>>>; 2] = std::array::from_fn(|h| cam_points[h].iter().map(|p| project(camera, p)).collect());
    let grid = Grid::build(camera, hands, &cam_vertices, &vertex_pixels);

    let vertex_visible: [Vec<bool>; 2] = std::array::from_fn(|h| {
        (0..hands[h].vertices.len())
            .map(|v| {
                let Some(px) = vertex_pixels[h][v].filter(|px| k.contains(px)) else { return false };
                let ring = hands[h].one_ring.of(v as u32);
                let own = |t: &Prepared| t.hand as usize == h && ring.contains(&t.index);
                grid.crossings(&px, cam_vertices[h][v], OCCLUSION_EPSILON, 1, own) == 0
            })
            .collect()
    });

    let keypoint_pixels: [[Option<Point2<f64>>; 21]; 2] = std::array::from_fn(|h| std::array::from_fn(|j| project(camera, &to_cam(&keypoints.positions[h][j]))));
    let keypoint_visible: [[bool; 21]; 2] = std::array::from_fn(|h| {
        std::array::from_fn(|j| match keypoints.vertex[h][j] {
            Some(v) => vertex_visible[h][v as usize],
            None => {
                let Some(px) = keypoint_pixels[h][j].filter(|px| k.contains(px)) else { return false };
                let p = to_cam(&keypoints.positions[h][j]);
                grid.crossings(&px, [p.x as f32, p.y as f32, p.z as f32], 0.0, 2, |_| false) == 1
            }
        })
    });
    CameraView { vertex_pixels, vertex_visible, keypoint_pixels, keypoint_visible }
}
