//! Which vertices and keypoints a camera sees: ray casts from the camera
//! centre against both hand meshes.
//!
//! # Why a per-camera image grid instead of a BVH
//!
//! Every ray of one camera starts at the same point, its optical centre. A
//! triangle can only block a ray whose pixel lies inside the triangle's
//! projection, so binning the triangles by the image tiles their projection
//! covers is an exact broad phase for exactly these rays: each ray is tested
//! against the few dozen triangles of its tile, with no tree to descend.
//! Building the grid is one pass over the triangles, cheaper than building a
//! BVH of posed meshes every frame (which is what a general BVH would need, the
//! meshes deform). The narrow phase uses the common origin too: three dot
//! products with precomputed edge-plane normals decide a hit (`Prepared`), and
//! the rays to the vertices of one tile are tested together, each triangle
//! against eight of them at once without a branch (`Packet`).
//!
//! Projections of a triangle's corners bound its image exactly for a pinhole
//! camera; for a fisheye the edges bow slightly, covered by a margin of a few
//! percent of the triangle's extent plus one pixel. A triangle crossing a
//! pinhole camera's plane (a shoulder or an upper arm beside the headset) is
//! binned by the box of its front part's image, which reaches to infinity on
//! the sides where its edges cross the plane ([`Grid::crossing_box`]); before,
//! such triangles were tested by every ray, and on the stereo rig they made six
//! in seven of all triangle tests. A triangle with some but not all corners
//! imaged by a fisheye (crossing the edge of its field of view) is still tested
//! against every ray; one with no imaged corner is behind a pinhole camera, or
//! outside a fisheye's field of view (its triangles are taken to be small), and
//! blocks nothing.
//!
//! # What visible means
//!
//! * A **vertex** is visible when it projects into the image and the segment
//!   from the camera centre to it crosses no triangle of either hand other
//!   than the vertex's own one-ring, up to [`OCCLUSION_EPSILON`] before the
//!   vertex (so a surface grazing the ray right at the vertex does not hide it).
//! * A **keypoint** that is a joint centre lies inside its hand, so the ray to
//!   it must cross the skin once to enter the finger or palm around it. It is
//!   visible when it projects into the image, the segment from the camera
//!   centre to it crosses the surfaces exactly once (anything else in between
//!   adds an entry and an exit), and that one crossing lies at most
//!   [`JOINT_DEPTH_TOLERANCE`] before the joint along the ray. Entering the hand
//!   once is not enough: a middle, ring or little MCP seen edge-on through the
//!   palm is entered once, 3 to 10 cm before the joint, and is hidden behind the
//!   palm in the image (issue 17). Fingertip keypoints are surface vertices and
//!   follow the vertex rule.
//!
//! # Why 25 mm
//!
//! On the default hand the bone-head joints lie 5–13 mm under the skin (the
//! nearest skin vertex in the rest pose: 4.6 mm from the little DIP, 6–12 mm
//! from the MCPs, 8.1 mm from the wrist, 13.3 mm from the thumb CMC). 25 mm
//! along the ray admits a 12 mm-deep knuckle seen up to about 60° from its
//! skin's normal. Measured on the stereo rig (3 sequences, every 7th of 200
//! frames) under the single-crossing rule alone: the wrist, the thumb's CMC and
//! MCP and the index MCP were entered at most 29 mm before the joint (p99
//! 21–28 mm, so 25 mm hides only the wrist seen across its widest side, 6 % of
//! its views), the PIPs and DIPs a median 8–21 mm before it (their tails, up to
//! 13 cm, are fingers pointing at the camera, seen through their own tips),
//! while the middle, ring and little MCPs were entered a median 33, 47 and
//! 56 mm before it, through the palm, with fewer than one view in ten through
//! skin of their own finger or metacarpal.

use nalgebra::{Isometry3, Point2, Point3};

use crate::rig::{project, Camera, CameraModel};

/// How far (m) in front of a vertex a surface must be to hide it.
pub const OCCLUSION_EPSILON: f32 = 1e-3;

/// How far (m) before a joint keypoint, along the ray from the camera, the skin
/// that the ray enters its hand through may lie for the joint to count as seen.
pub const JOINT_DEPTH_TOLERANCE: f32 = 0.025;

/// Tile edge of the broad-phase grid, as a multiple of the binned triangles' mean extent in
/// the image (the larger side of each one's padded pixel box): tiles much larger than the
/// triangles give each ray many triangles to test, much smaller ones bin each triangle into
/// many tiles. Measured with `cargo bench --bench labels` over fixed edges of 2–4 pixels:
/// 2.5 pixels was best on the stereo rig, whose triangles' boxes span 3.0 pixels on average,
/// and 4 on the quad fisheye rig, whose boxes (4.6 pixels) carry a pad for the bowed edges.
const TILE_PER_EXTENT: f64 = 0.95;
/// How near (m) to an image axis the point where a triangle's edge crosses a pinhole camera's
/// plane must be for [`Grid::crossing_box`] to open the box on both sides of it: rounding
/// cannot then put the crossing on the wrong side.
const CROSSING_TOLERANCE: f64 = 1e-6;
/// Bounds of the tile edge (pixels): a camera whose triangles are tiny or huge keeps a grid
/// of a sensible size.
const TILE_RANGE: (f64, f64) = (2.0, 32.0);
/// How far (pixels) a triangle's box reaches beyond its corners' pixels, so that rounding
/// cannot leave a tile it covers out of it. The grid's arithmetic is single precision, whose
/// rounding of the pixels of these images (up to a few thousand wide) is under 1e-3 of this.
const PIXEL_PAD: f32 = 1e-3;

/// Unlabelled geometry that hides the hands where it lies in front of them (the arms beyond
/// the cut, [`crate::body`]): its triangles count in every ray like a hand's.
pub struct Surface<'a> {
    /// World positions (m).
    pub vertices: &'a [[f32; 3]],
    /// Triangles as vertex indices.
    pub triangles: &'a [[u32; 3]],
}

/// A surface in one camera's frame: its triangles, its vertices in camera coordinates and
/// their pixels (`None` where the camera has no image of one).
struct Projected<'a> {
    triangles: &'a [[u32; 3]],
    vertices: Vec<[f32; 3]>,
    pixels: Vec<Option<Point2<f64>>>,
    /// What the grid bins the triangles by, a vertex's 12 bytes gathered per corner.
    corners: Vec<Corner>,
}

/// A vertex as the grid sees it: its pixel (NaN where the camera has none) and its depth
/// (camera z), in single precision (see [`PIXEL_PAD`]).
#[derive(Clone, Copy)]
struct Corner {
    pixel: [f32; 2],
    depth: f32,
}

impl Corner {
    fn imaged(&self) -> bool {
        !self.pixel[0].is_nan()
    }
}

/// One hand as the visibility pass sees it: world vertices and triangles.
pub struct HandGeometry<'a> {
    /// The posed mesh's vertices in the world frame (m).
    pub vertices: &'a [[f32; 3]],
    /// The mesh's triangles, as indices into `vertices`.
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
    /// The one-rings of a mesh of `vertices` vertices with these triangles.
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
    /// Whether each vertex `[hand][vertex]` is seen: on the image and not hidden by either hand
    /// (see the module docs).
    pub vertex_visible: [Vec<bool>; 2],
    /// Pixel of each keypoint `[hand][keypoint]` (rig convention), `None` where the camera model
    /// has no image of it; may lie off the image.
    pub keypoint_pixels: [[Option<Point2<f64>>; 21]; 2],
    /// Whether each keypoint `[hand][keypoint]` is seen: fingertips by the vertex rule, joint
    /// centres by the single-crossing rule (see the module docs).
    pub keypoint_visible: [[bool; 21]; 2],
}

/// A triangle in the camera frame, prepared for rays from the camera centre.
///
/// Every ray starts at the origin, so the ray along `dir` crosses the triangle
/// exactly when `dir` is on the same side of the three planes through the
/// origin and each edge: three dot products with precomputed edge normals, no
/// division, rejecting the many triangles of a tile the ray misses. Only a
/// hit divides, for its distance along the ray.
#[derive(Clone, Copy)]
struct Prepared {
    /// `v0 × v1`, `v1 × v2`, `v2 × v0`.
    edge_normals: [[f32; 3]; 3],
    /// The plane `normal · x = offset` of the triangle.
    normal: [f32; 3],
    offset: f32,
    /// Smallest depth (camera z) of the corners, the triangle's nearest depth.
    min_z: f32,
    /// Hand and triangle index, to skip a vertex's own one-ring.
    hand: u8,
    index: u32,
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl Prepared {
    fn new(corners: [[f32; 3]; 3], hand: u8, index: u32) -> Self {
        let [a, b, c] = corners;
        let normal = cross(sub(b, a), sub(c, a));
        Prepared {
            edge_normals: [cross(a, b), cross(b, c), cross(c, a)],
            normal,
            offset: dot(normal, a),
            min_z: a[2].min(b[2]).min(c[2]),
            hand,
            index,
        }
    }

    /// The ray parameter `t` where `t · dir` (from the camera centre) crosses the triangle's
    /// plane inside it, or -1 where it does not cross it: one expression without branches,
    /// so that [`Grid::hidden_lanes`] tests a triangle against many rays at once.
    #[inline(always)]
    fn crossing(&self, dir: [f32; 3]) -> f32 {
        let [s0, s1, s2] = self.edge_normals.map(|n| dot(dir, n));
        let inside = (s0 >= 0.0) & (s1 >= 0.0) & (s2 >= 0.0) | (s0 <= 0.0) & (s1 <= 0.0) & (s2 <= 0.0);
        let facing = dot(self.normal, dir);
        // Not where the ray runs in the triangle's plane.
        if inside & (facing.abs() >= 1e-20) {
            self.offset / facing
        } else {
            -1.0
        }
    }

    /// The ray parameter `t` where `t · dir` crosses the triangle, if it does for some `t > 0`.
    #[inline]
    fn hit(&self, dir: [f32; 3]) -> Option<f32> {
        let t = self.crossing(dir);
        (t > 0.0).then_some(t)
    }
}

/// The broad-phase grid of one camera: triangles per image tile.
struct Grid {
    /// Tiles per pixel, the inverse of the tile edge.
    tiles_per_pixel: f32,
    cols: usize,
    rows: usize,
    start: Vec<u32>,
    items: Vec<u32>,
    /// The binned triangles, nearest (smallest corner depth) first.
    triangles: Vec<Prepared>,
    /// Triangles without a bounded image, tested by every ray.
    everywhere: Vec<Prepared>,
}

impl Grid {
    /// The tiles `[first, last]` of the `n` along one axis that the pixels `lo..=hi` fall in,
    /// if any (pixel centres at integers, so pixel `x` covers `x - 0.5..x + 0.5`).
    fn tile_range(&self, lo: f32, hi: f32, n: usize) -> Option<(usize, usize)> {
        let (a, b) = ((lo + 0.5) * self.tiles_per_pixel, (hi + 0.5) * self.tiles_per_pixel);
        if b < 0.0 || a >= n as f32 {
            return None;
        }
        // Truncation is floor here (both are ≥ 0 once clamped), and much cheaper than `floor`;
        // clamped, both fit a u32, whose conversion is cheaper than usize's.
        Some((a.max(0.0) as u32 as usize, b.min((n - 1) as f32) as u32 as usize))
    }

    /// The padded pixel box `[x0, x1, y0, y1]` of a triangle whose corners are all imaged:
    /// for a pinhole camera the corners' pixels bound its image exactly (the pad only covers
    /// rounding); a fisheye's edges bow, covered by a few percent of its extent plus a pixel.
    fn pixel_box(corners: [Corner; 3], fisheye: bool) -> [f32; 4] {
        let [a, b, d] = corners.map(|c| c.pixel);
        let (x0, x1) = (a[0].min(b[0]).min(d[0]), a[0].max(b[0]).max(d[0]));
        let (y0, y1) = (a[1].min(b[1]).min(d[1]), a[1].max(b[1]).max(d[1]));
        let pad = PIXEL_PAD + if fisheye { 0.05 * (x1 - x0).max(y1 - y0) + 1.0 } else { 0.0 };
        [x0 - pad, x1 + pad, y0 - pad, y1 + pad]
    }

    /// The pixel box `[x0, x1, y0, y1]` of a pinhole camera's image of a triangle (camera
    /// frame) that crosses the camera's plane: only its part in front can block a ray, and
    /// that part's image is the hull of the front corners' pixels and of rays from them
    /// towards where its edges cross the plane (a point approaching the plane at `(x, y, 0)`
    /// runs off to infinity along `(fx·x, fy·y)`), so the box reaches to infinity on the side
    /// of each crossing. A crossing within [`CROSSING_TOLERANCE`] of an axis opens both sides.
    fn crossing_box(camera: &Camera, corners: [[f32; 3]; 3]) -> [f32; 4] {
        let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        let point = |c: [f32; 3]| Point3::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2]));
        for (i, &c) in corners.iter().enumerate() {
            let p = point(c);
            if let Some(px) = project(camera, &p) {
                b = [b[0].min(px.x), b[1].max(px.x), b[2].min(px.y), b[3].max(px.y)];
            }
            let q = point(corners[(i + 1) % 3]);
            if (p.z > 0.0) != (q.z > 0.0) {
                let crossing = p + (q - p) * (p.z / (p.z - q.z));
                for (coordinate, (lo, hi)) in [(crossing.x, (0, 1)), (crossing.y, (2, 3))] {
                    if coordinate < CROSSING_TOLERANCE {
                        b[lo] = f64::NEG_INFINITY;
                    }
                    if coordinate > -CROSSING_TOLERANCE {
                        b[hi] = f64::INFINITY;
                    }
                }
            }
        }
        let [x0, x1, y0, y1] = b.map(|x| x as f32);
        [x0 - PIXEL_PAD, x1 + PIXEL_PAD, y0 - PIXEL_PAD, y1 + PIXEL_PAD]
    }

    /// The tile edge for these triangles: [`TILE_PER_EXTENT`] times the mean larger side of
    /// the boxes of those on the image. [`Grid::build`] computes the boxes again rather than
    /// keeping them: a buffer of every triangle's box per camera and frame cost more (page
    /// faults) than the arithmetic.
    fn tile_edge(camera: &Camera, surfaces: &[Projected], fisheye: bool) -> f64 {
        let k = camera.intrinsics();
        let (width, height) = (k.width as f32, k.height as f32);
        let (mut sum, mut count) = (0.0, 0usize);
        for Projected { triangles, corners, .. } in surfaces {
            for t in *triangles {
                let corners = t.map(|v| corners[v as usize]);
                if corners.iter().all(Corner::imaged) {
                    let [x0, x1, y0, y1] = Grid::pixel_box(corners, fisheye);
                    if x1 >= -0.5 && y1 >= -0.5 && x0 + 0.5 < width && y0 + 0.5 < height {
                        sum += f64::from((x1 - x0).max(y1 - y0));
                        count += 1;
                    }
                }
            }
        }
        (TILE_PER_EXTENT * sum / count.max(1) as f64).clamp(TILE_RANGE.0, TILE_RANGE.1)
    }

    /// The grid of every triangle of `surfaces`, its tile edge sized by the hands' (the first
    /// two): the occluders beyond them are few and mostly out of view.
    /// Only the tiles of the pixels in `queried` (`[x0, x1, y0, y1]`) are filled: rays are
    /// cast only there, and an arm close to the camera would otherwise fill most of the grid.
    fn build(camera: &Camera, surfaces: &[Projected], queried: [f32; 4]) -> Grid {
        let k = camera.intrinsics();
        let fisheye = matches!(camera.model(), CameraModel::FisheyeEquidistant { .. });
        let tile = Grid::tile_edge(camera, &surfaces[..2], fisheye);
        let cols = (f64::from(k.width) / tile).ceil() as usize;
        let rows = (f64::from(k.height) / tile).ceil() as usize;
        let mut grid = Grid {
            tiles_per_pixel: (1.0 / tile) as f32,
            cols,
            rows,
            start: vec![0; cols * rows + 1],
            items: Vec::new(),
            everywhere: Vec::new(),
            triangles: Vec::new(),
        };
        let (Some(query_cols), Some(query_rows)) = (grid.tile_range(queried[0], queried[1], cols), grid.tile_range(queried[2], queried[3], rows))
        else {
            return grid; // Nothing is queried.
        };
        let within = |(a, b): (usize, usize), (lo, hi): (usize, usize)| (a.max(lo) <= b.min(hi)).then(|| (a.max(lo), b.min(hi)));
        // Binned triangles as (nearest depth, hand, triangle, tile rectangle); those tested by every ray.
        let mut binned: Vec<(f32, u8, u32, [u16; 4])> = Vec::new();
        let mut everywhere: Vec<Prepared> = Vec::new();
        let corners = |h: usize, t: &[u32; 3]| t.map(|v| surfaces[h].vertices[v as usize]);
        for (h, surface) in surfaces.iter().enumerate() {
            for (i, t) in surface.triangles.iter().enumerate() {
                let binned_by = t.map(|v| surface.corners[v as usize]);
                let [x0, x1, y0, y1] = match binned_by.map(|c| c.imaged()) {
                    [true, true, true] => Grid::pixel_box(binned_by, fisheye),
                    // No corner has an image: behind a pinhole camera, or for a fisheye the
                    // (small) triangle lies outside the field of view.
                    [false, false, false] => continue,
                    _ if !fisheye => Grid::crossing_box(camera, corners(h, t)),
                    _ => {
                        everywhere.push(Prepared::new(corners(h, t), h as u8, i as u32));
                        continue;
                    }
                };
                let columns = grid.tile_range(x0, x1, cols).and_then(|c| within(c, query_cols));
                let (Some((c0, c1)), Some((r0, r1))) = (columns, grid.tile_range(y0, y1, rows).and_then(|r| within(r, query_rows))) else {
                    continue; // Projects outside the queried pixels: blocks no ray cast.
                };
                let min_z = binned_by.iter().map(|c| c.depth).fold(f32::INFINITY, f32::min);
                binned.push((min_z, h as u8, i as u32, [c0, c1, r0, r1].map(|x| x as u16)));
            }
        }
        // Nearest first, so every tile's list is sorted by depth and a ray stops at its target's depth.
        radsort::sort_by_key(&mut binned, |&(z, _, _, _)| z);
        // A rectangle's tiles, row by row.
        let rows_of =
            |&[c0, c1, r0, r1]: &[u16; 4]| (usize::from(r0)..=usize::from(r1)).map(move |r| r * cols + usize::from(c0)..=r * cols + usize::from(c1));
        for (_, _, _, rect) in &binned {
            for row in rows_of(rect) {
                for count in &mut grid.start[row.start() + 1..=row.end() + 1] {
                    *count += 1;
                }
            }
        }
        for i in 0..cols * rows {
            grid.start[i + 1] += grid.start[i];
        }
        let mut fill = grid.start.clone();
        grid.items = vec![0; grid.start[cols * rows] as usize];
        for (id, (_, _, _, rect)) in binned.iter().enumerate() {
            for row in rows_of(rect) {
                for next in &mut fill[row] {
                    grid.items[*next as usize] = id as u32;
                    *next += 1;
                }
            }
        }
        grid.triangles = binned
            .iter()
            .map(|&(_, h, i, _)| Prepared::new(corners(usize::from(h), &surfaces[usize::from(h)].triangles[i as usize]), h, i))
            .collect();
        grid.everywhere = everywhere;
        grid
    }

    /// The tile of a pixel on the image.
    fn tile_of(&self, pixel: &Point2<f64>) -> u32 {
        let (x, y) = (pixel.x as f32, pixel.y as f32);
        let c = self.tile_range(x, x, self.cols).map_or(0, |(c, _)| c);
        let r = self.tile_range(y, y, self.rows).map_or(0, |(r, _)| r);
        (r * self.cols + c) as u32
    }

    /// The triangles binned in a tile, nearest first.
    fn cell(&self, tile: usize) -> impl Iterator<Item = &Prepared> {
        self.items[self.start[tile] as usize..self.start[tile + 1] as usize].iter().map(|&id| &self.triangles[id as usize])
    }

    /// The crossings of the segment from the camera centre to `target` (camera
    /// frame) that lie more than `epsilon` before it, ignoring triangles `skip`
    /// names: their ray parameters `t` (the target is at `t = 1`), in no
    /// particular order, found lazily so a caller stops at the first it needs.
    fn crossings<'g>(
        &'g self,
        pixel: &Point2<f64>,
        target: [f32; 3],
        epsilon: f32,
        skip: impl Fn(&Prepared) -> bool + 'g,
    ) -> impl Iterator<Item = f32> + 'g {
        let Segment { t_max, depth_max } = Segment::to(target, epsilon);
        let near = self.cell(self.tile_of(pixel) as usize).take_while(move |tri| tri.min_z < depth_max);
        near.chain(&self.everywhere).filter_map(move |tri| tri.hit(target).filter(|&t| t < t_max && !skip(tri)))
    }

    /// Which lanes of `packet`, rays to vertices imaged in `tile`, cross a triangle that
    /// `own` (given the lane) does not rule out: the vertex rule of [`Grid::crossings`] for
    /// many rays at once, each triangle of the tile tested against all the lanes still open.
    fn hidden_lanes(&self, tile: usize, packet: &Packet, own: impl Fn(usize, &Prepared) -> bool) -> u32 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: this CPU has AVX2.
            return unsafe { self.hidden_lanes_avx2(tile, packet, own) };
        }
        self.scan_lanes(tile, packet, own)
    }

    /// [`Grid::scan_lanes`] compiled for AVX2, which tests the eight lanes in one vector where
    /// the baseline x86-64 build (SSE2) takes two. Same operations in the same order (Rust
    /// does not contract them into FMAs), so the same results.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn hidden_lanes_avx2(&self, tile: usize, packet: &Packet, own: impl Fn(usize, &Prepared) -> bool) -> u32 {
        self.scan_lanes(tile, packet, own)
    }

    /// The scan of [`Grid::hidden_lanes`], inlined into each instruction set's copy.
    #[inline(always)]
    fn scan_lanes(&self, tile: usize, packet: &Packet, own: impl Fn(usize, &Prepared) -> bool) -> u32 {
        let all = (1u32 << packet.len) - 1;
        let mut open = all;
        let mut depth_limit = packet.deepest(open);
        for tri in self.cell(tile) {
            if tri.min_z >= depth_limit {
                break;
            }
            let still = packet.still_open(tri, open, &own);
            if still != open {
                open = still;
                depth_limit = packet.deepest(open);
            }
        }
        for tri in &self.everywhere {
            if open == 0 {
                break;
            }
            open = packet.still_open(tri, open, &own);
        }
        all & !open
    }
}

/// Where on the ray to a target a crossing must lie to hide it.
struct Segment {
    /// The ray parameter `epsilon` before the target (at `t = 1`).
    t_max: f32,
    /// The depth (camera z) at `t_max`; a triangle whose nearest corner is at or beyond it
    /// cannot be crossed before `t_max`, depth growing with `t` along a ray in front of the camera.
    depth_max: f32,
}

impl Segment {
    fn to(target: [f32; 3], epsilon: f32) -> Segment {
        let t_max = 1.0 - epsilon / dot(target, target).sqrt();
        Segment { t_max, depth_max: if target[2] > 0.0 { t_max * target[2] } else { f32::INFINITY } }
    }
}

/// Rays tested together, those to vertices imaged in one tile: each triangle of the tile is
/// loaded once for all of them, and the lanes' tests compile to vector instructions without
/// branches, where rays tested one by one mispredicted a branch at nearly every triangle.
const LANES: usize = 8;

/// Up to [`LANES`] rays from the camera centre, one per lane; unused lanes cross nothing.
struct Packet {
    /// The lanes' targets (camera frame), one array per coordinate.
    target: [[f32; LANES]; 3],
    t_max: [f32; LANES],
    depth_max: [f32; LANES],
    len: usize,
}

impl Packet {
    fn new(targets: impl ExactSizeIterator<Item = [f32; 3]>, epsilon: f32) -> Packet {
        let len = targets.len();
        assert!(len <= LANES, "{len} rays in a packet of {LANES} lanes");
        let mut packet = Packet { target: [[0.0; LANES]; 3], t_max: [f32::NEG_INFINITY; LANES], depth_max: [f32::NEG_INFINITY; LANES], len };
        for (lane, target) in targets.enumerate() {
            let Segment { t_max, depth_max } = Segment::to(target, epsilon);
            (packet.t_max[lane], packet.depth_max[lane]) = (t_max, depth_max);
            for (axis, &x) in target.iter().enumerate() {
                packet.target[axis][lane] = x;
            }
        }
        packet
    }

    /// The lanes (bits) whose segment `tri` crosses before its `t_max`.
    #[inline(always)]
    fn crossed_by(&self, tri: &Prepared) -> u32 {
        let mut crossed = [false; LANES];
        for (lane, crossed) in crossed.iter_mut().enumerate() {
            let t = tri.crossing([self.target[0][lane], self.target[1][lane], self.target[2][lane]]);
            *crossed = (t > 0.0) & (t < self.t_max[lane]) & (tri.min_z < self.depth_max[lane]);
        }
        crossed.iter().enumerate().fold(0, |bits, (lane, &c)| bits | (u32::from(c) << lane))
    }

    /// The lanes of `open` still open once `tri` closed those it hides.
    #[inline(always)]
    fn still_open(&self, tri: &Prepared, mut open: u32, own: &impl Fn(usize, &Prepared) -> bool) -> u32 {
        let mut hits = self.crossed_by(tri) & open;
        while hits != 0 {
            let lane = hits.trailing_zeros() as usize;
            hits &= hits - 1;
            if !own(lane, tri) {
                open &= !(1 << lane);
            }
        }
        open
    }

    /// The largest `depth_max` of the `open` lanes: no triangle at or beyond it can hide one.
    fn deepest(&self, open: u32) -> f32 {
        (0..self.len).filter(|lane| open & (1 << lane) != 0).map(|lane| self.depth_max[lane]).fold(f32::NEG_INFINITY, f32::max)
    }
}

/// The keypoints of both hands, with which of them are mesh vertices (fingertips).
pub struct Keypoints<'a> {
    /// World positions (m) of the 21 keypoints `[hand][keypoint]`, in the order of
    /// [`crate::assets::KEYPOINT_NAMES`].
    pub positions: [&'a [[f32; 3]; 21]; 2],
    /// For each keypoint the mesh vertex it is, if it is one.
    pub vertex: [&'a [Option<u32>; 21]; 2],
}

/// Projects both hands into `camera` and decides what it sees, with `occluders` hiding
/// them where they are in front.
pub fn camera_view(
    camera: &Camera,
    camera_from_world: &Isometry3<f64>,
    hands: &[HandGeometry; 2],
    occluders: &[Surface],
    keypoints: &Keypoints,
) -> CameraView {
    let k = camera.intrinsics();
    let to_cam = |p: &[f32; 3]| camera_from_world * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let project_surface = |vertices: &[[f32; 3]], triangles| {
        let points: Vec<Point3<f64>> = vertices.iter().map(to_cam).collect();
        let pixels: Vec<Option<Point2<f64>>> = points.iter().map(|p| project(camera, p)).collect();
        let corners = points
            .iter()
            .zip(&pixels)
            .map(|(p, px)| Corner { pixel: px.map_or([f32::NAN; 2], |px| [px.x as f32, px.y as f32]), depth: p.z as f32 })
            .collect();
        Projected { triangles, vertices: points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(), pixels, corners }
    };
    let mut surfaces: Vec<Projected> = hands
        .iter()
        .map(|hand| project_surface(hand.vertices, hand.triangles))
        .chain(occluders.iter().map(|o| project_surface(o.vertices, o.triangles)))
        .collect();
    let keypoint_pixels: [[Option<Point2<f64>>; 21]; 2] =
        std::array::from_fn(|h| std::array::from_fn(|j| project(camera, &to_cam(&keypoints.positions[h][j]))));
    // Every pixel a ray is cast to: the hands' vertices and keypoints in the image.
    let hand_pixels = surfaces[..2].iter().flat_map(|s| s.pixels.iter()).chain(keypoint_pixels.iter().flatten());
    let queried =
        hand_pixels.flatten().filter(|p| k.contains(p)).fold([f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY], |b, p| {
            [b[0].min(p.x), b[1].max(p.x), b[2].min(p.y), b[3].max(p.y)]
        });
    let grid = Grid::build(camera, &surfaces, queried.map(|x| x as f32));
    let vertex_pixels = [std::mem::take(&mut surfaces[0].pixels), std::mem::take(&mut surfaces[1].pixels)];
    let cam_vertices = [&surfaces[0].vertices, &surfaces[1].vertices];

    // Rays in tile order, so that consecutive rays test the same (cache-warm) triangles.
    let mut rays: Vec<(u32, u8, u32)> = Vec::new();
    for (h, pixels) in vertex_pixels.iter().enumerate() {
        for (v, px) in pixels.iter().enumerate() {
            if let Some(px) = px.filter(|px| k.contains(px)) {
                rays.push((grid.tile_of(&px), h as u8, v as u32));
            }
        }
    }
    radsort::sort_by_key(&mut rays, |&(tile, _, _)| tile);
    let mut vertex_visible: [Vec<bool>; 2] = std::array::from_fn(|h| vec![false; hands[h].vertices.len()]);
    for packet_rays in rays.chunk_by(|a, b| a.0 == b.0).flat_map(|tile_rays| tile_rays.chunks(LANES)) {
        let target = |&(_, h, v): &(u32, u8, u32)| cam_vertices[usize::from(h)][v as usize];
        let packet = Packet::new(packet_rays.iter().map(target), OCCLUSION_EPSILON);
        let rings: [&[u32]; LANES] =
            std::array::from_fn(|lane| packet_rays.get(lane).map_or(&[][..], |&(_, h, v)| hands[usize::from(h)].one_ring.of(v)));
        let own = |lane: usize, t: &Prepared| t.hand == packet_rays[lane].1 && rings[lane].contains(&t.index);
        let hidden = grid.hidden_lanes(packet_rays[0].0 as usize, &packet, own);
        for (lane, &(_, h, v)) in packet_rays.iter().enumerate() {
            vertex_visible[usize::from(h)][v as usize] = hidden & (1 << lane) == 0;
        }
    }

    let keypoint_visible: [[bool; 21]; 2] = std::array::from_fn(|h| {
        std::array::from_fn(|j| match keypoints.vertex[h][j] {
            Some(v) => vertex_visible[h][v as usize],
            None => {
                let Some(px) = keypoint_pixels[h][j].filter(|px| k.contains(px)) else { return false };
                let p = to_cam(&keypoints.positions[h][j]);
                let mut crossings = grid.crossings(&px, [p.x as f32, p.y as f32, p.z as f32], 0.0, |_| false);
                match (crossings.next(), crossings.next()) {
                    // Entered once, through skin near enough to the joint to show it.
                    (Some(t), None) => (1.0 - f64::from(t)) * p.coords.norm() <= f64::from(JOINT_DEPTH_TOLERANCE),
                    _ => false,
                }
            }
        })
    });
    CameraView { vertex_pixels, vertex_visible, keypoint_pixels, keypoint_visible }
}
