//! Shapes with known geometry for tests, benchmarks and demonstrations of
//! the collision code: spheres, open tubes and a self-overlapping coil, whose
//! inside, penetration depth and overlap volume have closed forms.

use std::collections::HashMap;
use std::f64::consts::{PI, TAU};

use nalgebra::Vector3;

use crate::TriMesh;

type V3 = Vector3<f64>;

/// A sphere of `radius` around `centre`: an icosahedron subdivided
/// `subdivisions` times with its vertices pushed onto the sphere
/// (`10·4ⁿ + 2` vertices). Closed, outward-oriented. Vertex 1 lies in the
/// direction `(1, φ, 0)` from the centre (φ the golden ratio) and vertex 2
/// exactly opposite, which lets tests put vertices at known depths.
pub fn icosphere(centre: [f64; 3], radius: f64, subdivisions: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut points: Vec<V3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| V3::from(*p).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoint: HashMap<(u32, u32), u32> = HashMap::new();
        let mut mid = |a: u32, b: u32, points: &mut Vec<V3>| {
            *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                points.push(((points[a as usize] + points[b as usize]) / 2.0).normalize());
                (points.len() - 1) as u32
            })
        };
        faces = faces
            .iter()
            .flat_map(|&[a, b, c]| {
                let ab = mid(a, b, &mut points);
                let bc = mid(b, c, &mut points);
                let ca = mid(c, a, &mut points);
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    let centre = V3::from(centre);
    to_mesh(points.iter().map(|p| centre + p * radius), faces)
}

/// An open circular tube along the z axis from `z = 0` to `z = length`,
/// `rings` circles of `segments` vertices; both ends are open (boundary
/// loops), so it is closed only by the cap rule of [`crate::Solid`].
pub fn open_tube(radius: f64, length: f64, rings: usize, segments: usize) -> TriMesh {
    swept_circle(radius, rings, segments, |s| (V3::new(0.0, 0.0, s * length), V3::x(), V3::y()))
}

/// A tube wound along a helix that runs `angle` radians (more than a full
/// turn) around the z axis at `major_radius`, rising `pitch` per turn, open
/// at both ends. With `pitch < 2·tube_radius` its last `angle − 2π` radians
/// overlap its first ones: a connected surface that passes through itself.
///
/// Its cross-sections are exact circles of `tube_radius` in the half-planes
/// through the z axis (not perpendicular to the helix), which gives closed
/// forms: in each such half-plane over the overlapping angles the two circles
/// are `pitch` apart, so the doubly covered region has the volume
/// `lens(tube_radius, pitch) · major_radius · (angle − 2π)` (Pappus), and the
/// deepest vertex of the upper turn lies `2·tube_radius − pitch` inside the
/// lower one (for `pitch ≥ tube_radius`). The caps from the cap rule lie in
/// the end half-planes, so they add nothing to the overlap.
pub fn coil(major_radius: f64, tube_radius: f64, pitch: f64, angle: f64, rings: usize, segments: usize) -> TriMesh {
    swept_circle(tube_radius, rings, segments, |s| {
        let phi = s * angle;
        let radial = V3::new(phi.cos(), phi.sin(), 0.0);
        (radial * major_radius + V3::z() * (pitch * phi / TAU), radial, -V3::z())
    })
}

/// Area of the lens where two discs of radius `r` with centres `d` apart
/// overlap (zero when `d ≥ 2r`).
pub fn lens_area(r: f64, d: f64) -> f64 {
    if d >= 2.0 * r {
        return 0.0;
    }
    2.0 * r * r * (d / (2.0 * r)).acos() - d / 2.0 * (4.0 * r * r - d * d).sqrt()
}

/// Volume of the lens where two balls of radius `r` with centres `d` apart
/// overlap (zero when `d ≥ 2r`).
pub fn lens_volume(r: f64, d: f64) -> f64 {
    if d >= 2.0 * r {
        return 0.0;
    }
    PI * (4.0 * r + d) * (2.0 * r - d).powi(2) / 12.0
}

/// Circles of `radius` in the planes spanned by `(u, v)` at the centres that
/// `frame(s)` gives for `s` from 0 to 1, joined into a tube. The sweep must
/// advance along `u × v` for the triangles to face outwards.
fn swept_circle(radius: f64, rings: usize, segments: usize, frame: impl Fn(f64) -> (V3, V3, V3)) -> TriMesh {
    let mut points = Vec::with_capacity(rings * segments);
    for k in 0..rings {
        let (c, u, v) = frame(k as f64 / (rings - 1) as f64);
        for j in 0..segments {
            let theta = TAU * j as f64 / segments as f64;
            points.push(c + (u * theta.cos() + v * theta.sin()) * radius);
        }
    }
    let idx = |k: usize, j: usize| (k * segments + j % segments) as u32;
    let mut faces = Vec::with_capacity(2 * (rings - 1) * segments);
    for k in 0..rings - 1 {
        for j in 0..segments {
            faces.push([idx(k, j), idx(k, j + 1), idx(k + 1, j + 1)]);
            faces.push([idx(k, j), idx(k + 1, j + 1), idx(k + 1, j)]);
        }
    }
    to_mesh(points.into_iter(), faces)
}

fn to_mesh(points: impl Iterator<Item = V3>, faces: Vec<[u32; 3]>) -> TriMesh {
    TriMesh::new(points.map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(), faces)
}
