//! Inside tests, penetration metrics and refinement on shapes with known
//! answers (`handmesh::shapes`).

use std::f64::consts::{PI, TAU};

use handmesh::metrics::{edge_strains, CollisionMetrics};
use handmesh::penetration::{penetrations_into, self_penetrations};
use handmesh::separate::separate;
use handmesh::shapes::{coil, icosphere, lens_area, lens_volume, open_tube};
use handmesh::volume::{intersection_volume, self_intersection_volume, Occupancy};
use handmesh::{refine, RefineConfig, Solid, Topology, TriMesh};
use nalgebra::Vector3;

type V3 = Vector3<f64>;

/// Unit vector towards icosphere vertex 1 (vertex 2 is opposite).
fn vertex_axis() -> V3 {
    V3::new(1.0, (1.0 + 5f64.sqrt()) / 2.0, 0.0).normalize()
}

/// Two spheres of radius `r` whose centres are `d` apart along [`vertex_axis`].
fn two_spheres(r: f64, d: f64) -> [TriMesh; 2] {
    let c = vertex_axis() * d;
    [icosphere([0.0; 3], r, 4), icosphere([c.x, c.y, c.z], r, 4)]
}

/// The test coil: tube radius 1 cm, pitch 1.2 cm, 4 cm from the axis, one
/// and a half turns, so the last half turn overlaps the first.
const COIL: (f64, f64, f64, f64) = (0.04, 0.01, 0.012, 3.0 * PI);

fn test_coil(pitch: f64) -> TriMesh {
    coil(COIL.0, COIL.1, pitch, COIL.3, 100, 32)
}

fn rel_err(got: f64, want: f64) -> f64 {
    (got - want).abs() / want
}

/// ARAP keeps the shape: edges change length by under 2% on average and
/// nine in ten by under 5% (the rest are where surfaces now touch, flattened).
fn assert_edges_kept(mut strains: Vec<f64>) {
    strains.sort_by(f64::total_cmp);
    let mean = strains.iter().sum::<f64>() / strains.len() as f64;
    let p90 = strains[strains.len() * 9 / 10];
    assert!(mean < 0.02 && p90 < 0.05, "edge strain mean {mean}, 90th percentile {p90}");
}

#[test]
fn sphere_contains_points_inside_and_not_outside() {
    let r = 0.03;
    let sphere = Solid::new(&icosphere([0.01, -0.02, 0.005], r, 3)).unwrap();
    let centre = V3::new(0.01, -0.02, 0.005);
    assert_eq!(sphere.winding_number(centre), 1);
    for dir in [V3::x(), V3::y(), V3::z(), -V3::x(), V3::new(1.0, -1.0, 1.0).normalize()] {
        assert!(sphere.contains(centre + dir * 0.95 * r), "0.95 r along {dir:?} is inside");
        assert!(!sphere.contains(centre + dir * 1.05 * r), "1.05 r along {dir:?} is outside");
        assert_eq!(sphere.winding_number(centre + dir * 3.0 * r), 0);
    }
    // A closed sphere gets no cap and does not pass through itself.
    assert_eq!(sphere.triangle_count(), 20 * 4usize.pow(3));
    assert!(self_penetrations(&sphere).is_empty());
    assert_eq!(self_intersection_volume(&sphere, 0.002), 0.0);
}

#[test]
fn inside_out_sphere_has_negative_winding_and_contains_nothing() {
    let sphere = Solid::new(&icosphere([0.0; 3], 0.03, 2).flipped()).unwrap();
    assert_eq!(sphere.winding_number(V3::zeros()), -1);
    assert!(!sphere.contains(V3::zeros()));
}

#[test]
fn open_tube_is_closed_by_a_cap_over_each_end() {
    let (radius, length, segments) = (0.01, 0.05, 24);
    let tube = open_tube(radius, length, 11, segments);
    assert_eq!(Topology::new(&tube).report().boundary_loops, vec![segments, segments]);
    let solid = Solid::new(&tube).unwrap();
    assert_eq!(solid.triangle_count(), tube.triangles.len() + 2 * segments);
    // Near both open ends and in the middle, on and off the axis: inside.
    for z in [0.001, 0.025, 0.049] {
        for (x, y) in [(0.0, 0.0), (0.006, 0.002), (-0.003, -0.007)] {
            assert!(solid.contains(V3::new(x, y, z)), "({x}, {y}, {z}) is inside the capped tube");
        }
    }
    // Just past each cap, and outside the wall: outside.
    for p in [V3::new(0.0, 0.0, -0.001), V3::new(0.002, 0.0, 0.051), V3::new(0.0105, 0.0, 0.02)] {
        assert!(!solid.contains(p), "{p:?} is outside");
    }
    // The capped tube is a cylinder: its voxel volume is π r² L.
    let (lo, hi) = solid.bounds();
    let grid = handmesh::volume::VoxelGrid::covering(lo, hi, 0.0005).unwrap();
    let inside = grid.winding_field(&solid).iter().filter(|&&w| w == 1).count();
    let want = PI * radius * radius * length * (segments as f64 / TAU * (TAU / segments as f64).sin());
    assert!(rel_err(inside as f64 * grid.voxel_volume(), want) < 0.02);
}

#[test]
fn overlapping_spheres_have_the_lens_depth_and_volume() {
    let (r, d) = (0.03, 0.04);
    let [a, b] = two_spheres(r, d);
    let (sa, sb) = (Solid::new(&a).unwrap(), Solid::new(&b).unwrap());
    let a_in_b = penetrations_into(&sa, &sb);
    let b_in_a = penetrations_into(&sb, &sa);
    assert!(!a_in_b.is_empty() && a_in_b.len() == b_in_a.len());
    // Vertex 1 of A is the deepest point of A in B: 2r − d from B's surface.
    let deepest = a_in_b.iter().max_by(|p, q| p.depth.total_cmp(&q.depth)).unwrap();
    assert_eq!(deepest.vertex, 1);
    assert!(rel_err(deepest.depth, 2.0 * r - d) < 0.01, "depth {}", deepest.depth);
    // Only vertices of A that really are in B's ball are reported.
    let c = vertex_axis() * d;
    for p in &a_in_b {
        assert!((sa.position(p.vertex) - c).norm() < r * 1.001);
    }
    let want = lens_volume(r, d);
    assert!(rel_err(intersection_volume(&sa, &sb, 0.001), want) < 0.03);
    assert!(rel_err(intersection_volume(&sa, &sb, 0.005), want) < 0.25);

    let metrics = CollisionMetrics::measure(&[a.clone(), b.clone()], &[0.001]).unwrap();
    assert!(rel_err(metrics.max_depth_mm(), (2.0 * r - d) * 1e3) < 0.01);
    assert_eq!(metrics.meshes[0].penetration.penetrating_vertices, 0);
    assert!(rel_err(metrics.pairs[0].volumes[0].volume_cm3, want * 1e6) < 0.03);

    // The same two spheres as one mesh: the lens is now a self-intersection.
    let mut union = a.clone();
    let offset = a.positions.len() as u32;
    union.positions.extend(&b.positions);
    union.triangles.extend(b.triangles.iter().map(|t| t.map(|v| v + offset)));
    let su = Solid::new(&union).unwrap();
    let own = self_penetrations(&su);
    assert_eq!(own.len(), a_in_b.len() + b_in_a.len());
    assert!(rel_err(own.iter().map(|p| p.depth).fold(0.0, f64::max), 2.0 * r - d) < 0.01);
    assert!(rel_err(self_intersection_volume(&su, 0.001), want) < 0.03);
}

#[test]
fn apart_spheres_do_not_penetrate() {
    let metrics = CollisionMetrics::measure(&two_spheres(0.03, 0.061), &[0.005]).unwrap();
    assert_eq!(metrics.penetrating_vertices(), 0);
    assert_eq!(metrics.pairs[0].volumes[0].volume_cm3, 0.0);
}

#[test]
fn coil_through_itself_has_the_known_depth_and_overlap() {
    let (major, tube, pitch, angle) = COIL;
    let mesh = test_coil(pitch);
    assert_eq!(Topology::new(&mesh).connected_components(), 1);
    let solid = Solid::new(&mesh).unwrap();
    let pens = self_penetrations(&solid);
    let depth = pens.iter().map(|p| p.depth).fold(0.0, f64::max);
    assert!(rel_err(depth, 2.0 * tube - pitch) < 0.03, "depth {depth}");
    // Only vertices on the overlapping turns (first and last half turn).
    let rings = 100;
    let segments = mesh.positions.len() / rings;
    for p in &pens {
        let phi = (p.vertex as usize / segments) as f64 / (rings - 1) as f64 * angle;
        assert!(phi <= angle - TAU + 0.1 || phi >= TAU - 0.1, "vertex at φ = {phi} is not on an overlapping turn");
    }
    let want = lens_area(tube, pitch) * major * (angle - TAU);
    let fine = self_intersection_volume(&solid, 0.001);
    assert!(rel_err(fine, want) < 0.05, "volume {fine} m³, want {want}");
}

#[test]
fn coil_with_wide_pitch_is_tight_but_does_not_penetrate() {
    let solid = Solid::new(&test_coil(0.021)).unwrap();
    assert!(self_penetrations(&solid).is_empty());
    assert_eq!(self_intersection_volume(&solid, 0.002), 0.0);
}

#[test]
fn refinement_pulls_the_coil_out_of_itself_and_keeps_its_edges() {
    let input = test_coil(COIL.2);
    let mut meshes = [input.clone()];
    let report = refine(&mut meshes, &RefineConfig { voxel_sizes: vec![0.001], ..RefineConfig::default() }).unwrap();
    let (before, after) = (report.before.max_depth_mm(), report.after.max_depth_mm());
    assert!(before > 7.0);
    assert!(after <= 0.05 * before, "max depth {before} → {after} mm");
    assert!(report.after.meshes[0].volumes[0].volume_cm3 < 0.05 * report.before.meshes[0].volumes[0].volume_cm3);
    assert_edges_kept(edge_strains(&input, &meshes[0]));
}

#[test]
fn refinement_separates_two_spheres_pushed_together() {
    let input = two_spheres(0.03, 0.05);
    let mut meshes = input.clone();
    let report = refine(&mut meshes, &RefineConfig { voxel_sizes: vec![0.001], ..RefineConfig::default() }).unwrap();
    let (before, after) = (report.before.max_depth_mm(), report.after.max_depth_mm());
    assert!(rel_err(before, 10.0) < 0.01);
    assert!(after <= 0.05 * before, "max depth {before} → {after} mm");
    assert!(report.after.pairs[0].volumes[0].volume_cm3 < 0.05 * report.before.pairs[0].volumes[0].volume_cm3);
    for (a, b) in input.iter().zip(&meshes) {
        assert_edges_kept(edge_strains(a, b));
    }
}

#[test]
fn occupancy_counts_the_volume_shared_with_a_solid_moved_by_whole_voxels() {
    let (r, size) = (0.03, 0.002);
    let [a, b] = two_spheres(r, 0.02);
    let (sa, sb) = (Solid::new(&a).unwrap(), Solid::new(&b).unwrap());
    let (oa, ob) = (Occupancy::of(&sa, size).unwrap(), Occupancy::of(&sb, size).unwrap());
    // The same lattice, the same rays: the same voxels.
    assert_eq!(oa.shared_volume(&ob, [0; 3]), intersection_volume(&sa, &sb, size));
    let shift: [i64; 3] = [3, -2, 1];
    let mut moved = b.clone();
    for p in &mut moved.positions {
        for k in 0..3 {
            p[k] += (shift[k] as f64 * size) as f32;
        }
    }
    let want = intersection_volume(&sa, &Solid::new(&moved).unwrap(), size);
    assert!(rel_err(oa.shared_volume(&ob, shift), want) < 0.01, "{} vs {want}", oa.shared_volume(&ob, shift));
    assert_eq!(oa.shared_volume(&ob, [100, 0, 0]), 0.0);
}

#[test]
fn grossly_overlapping_spheres_are_moved_apart_rigidly_by_the_shortest_translation() {
    let (r, d) = (0.03, 0.01);
    let input = two_spheres(r, d);
    let mut meshes = input.clone();
    let config = RefineConfig::default().separation;
    let (separations, moved) = separate(&mut meshes, &config).unwrap();
    assert_eq!(separations.len(), 1);
    let s = &separations[0];
    assert!(rel_err(s.shared_cm3, lens_volume(r, d) * 1e6) < 0.03, "{s:?}");
    assert!(s.residual_cm3 <= config.residual_fraction * s.shared_cm3, "{s:?}");
    // Half each, opposite ways, rigidly.
    assert_eq!(moved[0], -moved[1]);
    for ((a, b), t) in input.iter().zip(&meshes).zip(&moved) {
        let shift = a.positions.iter().zip(&b.positions).map(|(p, q)| (V3::from(q.map(f64::from)) - V3::from(p.map(f64::from)) - t).norm());
        assert!(shift.fold(0.0, f64::max) < 1e-6);
    }
    // The centres end where the lens holds the residual fraction: 2r − 3.0 mm apart.
    let centre = |m: &TriMesh| m.positions.iter().map(|p| V3::from(p.map(f64::from))).sum::<V3>() / m.positions.len() as f64;
    let apart = (centre(&meshes[1]) - centre(&meshes[0])).norm();
    let want = 2.0 * r - (12.0 * config.residual_fraction * lens_volume(r, d) / (PI * (6.0 * r))).sqrt();
    assert!((apart - want).abs() < config.voxel_size, "centres {apart} m apart, want {want}");
    // A contact is left to the local refinement.
    let mut contact = two_spheres(r, 0.05);
    assert!(separate(&mut contact, &config).unwrap().0.is_empty());
}

#[test]
fn refinement_keeps_within_the_distortion_bound_and_says_so() {
    let input = two_spheres(0.03, 0.05);
    let mut meshes = input.clone();
    // Resolving this overlap moves vertices 5 mm. Pushed a fifth of the way at a time, they
    // creep out, and a 3 mm bound stops them part way.
    let config = RefineConfig { voxel_sizes: Vec::new(), max_displacement: 0.003, push_fraction: 0.2, ..RefineConfig::default() };
    let report = refine(&mut meshes, &config).unwrap();
    assert!(report.bounded && !report.converged, "{report:?}");
    assert!(report.after.max_depth_mm() < 0.8 * report.before.max_depth_mm(), "{report:?}");
    for ((a, b), d) in input.iter().zip(&meshes).zip(&report.distortion) {
        let moved = a.positions.iter().zip(&b.positions).map(|(p, q)| (V3::from(q.map(f64::from)) - V3::from(p.map(f64::from))).norm());
        let moved = moved.fold(0.0, f64::max);
        assert!(moved <= config.max_displacement + 1e-6 && (d.max_displacement_mm - 1e3 * moved).abs() < 1e-3, "moved {moved} m, {d:?}");
    }
}

#[test]
fn winding_grids_along_every_axis_agree_with_the_solid() {
    // The coil overlaps itself (winding 2 where the last half turn meets the first) and is
    // open at both ends (capped like a hand's forearm cut).
    let coil = test_coil(COIL.2);
    let loops = Topology::new(&coil).boundary_loops();
    let solid = Solid::new(&coil).unwrap();
    let (lo, hi) = solid.bounds();
    let grids = [0, 1, 2].map(|axis| handmesh::inside::WindingGrid::new(axis, &coil.positions, &coil.triangles, &loops));
    let mut counts = [0usize; 3];
    let n = 23;
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                // Off the lattice of the coil's own vertices, so no point lies on the surface.
                let t = |s: usize, a: usize| lo[a] + (hi[a] - lo[a]) * (s as f64 + 0.37 + 0.11 * a as f64) / n as f64;
                let p = V3::new(t(i, 0), t(j, 1), t(k, 2));
                let want = solid.winding_number(p);
                counts[want.clamp(0, 2) as usize] += 1;
                for grid in &grids {
                    assert_eq!(grid.winding(p), want, "along axis {} at {p:?}", grid.axis());
                    let mut line = Vec::new();
                    grid.crossings(p, |height, exit| line.push((height, exit)));
                    assert_eq!(handmesh::inside::WindingGrid::winding_on_line(&line, p[grid.axis()]), want);
                }
            }
        }
    }
    assert!(counts[1] > 100 && counts[2] > 10, "points outside, inside once, inside twice: {counts:?}");
}
