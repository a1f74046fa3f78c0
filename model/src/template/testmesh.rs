//! Small synthetic template meshes (grids, tubes, icospheres).
//!
//! The real templates come from the dataset; these exist so that the precomputation and the
//! network can be exercised, tested and benchmarked at any size without one.

use handmesh::TriMesh;

/// A planar `nx × ny` vertex grid in the z = 0 plane with 1 cm spacing, two CCW triangles per
/// cell.
pub fn grid(nx: usize, ny: usize) -> TriMesh {
    let positions = (0..ny).flat_map(|y| (0..nx).map(move |x| [x as f32 * 0.01, y as f32 * 0.01, 0.0])).collect();
    let mut triangles = Vec::new();
    for y in 0..ny - 1 {
        for x in 0..nx - 1 {
            let i = (y * nx + x) as u32;
            let (r, u, ru) = (i + 1, i + nx as u32, i + nx as u32 + 1);
            triangles.push([i, r, ru]);
            triangles.push([i, ru, u]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// An open cylinder (forearm-like) of `rings` rings of `segments` vertices, radius 3 cm,
/// 1 cm between rings along +z.
pub fn tube(segments: usize, rings: usize) -> TriMesh {
    let positions = (0..rings)
        .flat_map(|r| {
            (0..segments).map(move |s| {
                let a = s as f32 / segments as f32 * std::f32::consts::TAU;
                [0.03 * a.cos(), 0.03 * a.sin(), r as f32 * 0.01]
            })
        })
        .collect();
    let mut triangles = Vec::new();
    for r in 0..rings - 1 {
        for s in 0..segments {
            let i = (r * segments + s) as u32;
            let n = (r * segments + (s + 1) % segments) as u32;
            let (iu, nu) = (i + segments as u32, n + segments as u32);
            triangles.push([i, n, nu]);
            triangles.push([i, nu, iu]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// The mirror image of a mesh through the x = 0 plane, with triangles flipped so that they
/// stay counter-clockwise seen from outside — how the left hand template relates to the right.
pub fn mirrored(mesh: &TriMesh) -> TriMesh {
    TriMesh::new(mesh.positions.iter().map(|p| [-p[0], p[1], p[2]]).collect(), mesh.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect())
}
