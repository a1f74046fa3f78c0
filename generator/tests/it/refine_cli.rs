//! `synthgen refine` end to end: OBJ in, refined OBJ out, metrics printed.

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

use handmesh::metrics::CollisionMetrics;
use handmesh::shapes::icosphere;
use handmesh::TriMesh;

fn write_obj(mesh: &TriMesh, path: &Path) {
    let mut s = String::new();
    for p in &mesh.positions {
        writeln!(s, "v {} {} {}", p[0], p[1], p[2]).unwrap();
    }
    for t in &mesh.triangles {
        writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1).unwrap();
    }
    std::fs::write(path, s).unwrap();
}

fn read_obj(path: &Path) -> TriMesh {
    let obj = synthgen::assets::obj_io::read_obj(path).unwrap();
    TriMesh::new(obj.positions, obj.triangles)
}

fn synthgen(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).output().expect("synthgen runs")
}

#[test]
fn refine_separates_two_overlapping_spheres_written_as_obj() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    write_obj(&icosphere([0.0; 3], 0.03, 3), Path::new(&p("a.obj")));
    write_obj(&icosphere([0.045, 0.0, 0.01], 0.03, 3), Path::new(&p("b.obj")));
    let inputs = format!("{},{}", p("a.obj"), p("b.obj"));
    let outputs = format!("{},{}", p("a_ref.obj"), p("b_ref.obj"));
    let out = synthgen(&["refine", "--in", &inputs, "--out", &outputs]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("before:") && stdout.contains("after:") && stdout.contains("no vertex penetrates"), "{stdout}");

    let refined = [read_obj(Path::new(&p("a_ref.obj"))), read_obj(Path::new(&p("b_ref.obj")))];
    assert_eq!(refined[0].positions.len(), 642);
    let metrics = CollisionMetrics::measure(&refined, &[]).unwrap();
    assert_eq!(metrics.penetrating_vertices(), 0, "{metrics}");
}

/// The `v` and `f` lines of an OBJ, as written (1-based face indices kept).
fn obj_lines(path: &Path) -> (Vec<[f32; 3]>, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    let vertices = text.lines().filter_map(|l| l.strip_prefix("v ")).map(|l| {
        let v: Vec<f32> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        [v[0], v[1], v[2]]
    });
    (vertices.collect(), text.lines().filter(|l| l.starts_with("f ")).map(str::to_owned).collect())
}

/// Dense labels need vertex i of the output to be vertex i of the input: the refined mesh
/// keeps the input's vertex order (not the order of first use in the faces) and its faces,
/// with a vertex split at a seam moved together with its twin.
#[test]
fn refine_keeps_the_inputs_vertex_order_and_faces() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let sphere = |centre| {
        let mesh = icosphere(centre, 0.03, 3);
        // Reversed: the faces use the vertices in an order unlike the file's.
        let n = mesh.positions.len() as u32;
        let mut positions: Vec<[f32; 3]> = mesh.positions.iter().rev().copied().collect();
        let mut triangles: Vec<[u32; 3]> = mesh.triangles.iter().map(|t| t.map(|v| n - 1 - v)).collect();
        // A seam: the first triangle's first corner gets its own copy of the vertex.
        positions.push(positions[triangles[0][0] as usize]);
        triangles[0][0] = n;
        TriMesh::new(positions, triangles)
    };
    let inputs = [sphere([0.0; 3]), sphere([0.045, 0.0, 0.01])];
    write_obj(&inputs[0], &p("a.obj"));
    write_obj(&inputs[1], &p("b.obj"));
    let names = |a: &str, b: &str| format!("{},{}", p(a).display(), p(b).display());
    let out = synthgen(&["refine", "--in", &names("a.obj", "b.obj"), "--out", &names("a_ref.obj", "b_ref.obj")]);
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    for (input, [original, refined]) in inputs.iter().zip([["a.obj", "a_ref.obj"], ["b.obj", "b_ref.obj"]]) {
        let ((before, faces_before), (after, faces_after)) = (obj_lines(&p(original)), obj_lines(&p(refined)));
        assert_eq!(faces_after, faces_before);
        assert_eq!(after.len(), input.positions.len());
        let moved = |i: usize| (0..3).map(|k| (after[i][k] - before[i][k]).powi(2)).sum::<f32>().sqrt();
        // Renumbered vertices would be ~4 cm (the sphere's mean chord) from their inputs.
        let worst = (0..after.len()).map(moved).fold(0.0, f32::max);
        assert!(worst < 0.02, "a vertex moved {worst} m");
        let seam = input.triangles[0][0] as usize;
        let twin = input.positions.iter().position(|q| *q == input.positions[seam]).unwrap();
        assert!(twin != seam && after[seam] == after[twin], "the seam's copies came apart");
    }
}

#[test]
fn refine_errors_name_the_file_and_the_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.obj").display().to_string();
    let out = synthgen(&["refine", "--in", &missing, "--out", "x.obj"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(&missing));

    let out = synthgen(&["refine", "--in", "a.obj,b.obj", "--out", "x.obj"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--in names 2 files but --out names 1"));
}

/// Refines two spheres written as OBJ with `extra` flags; returns the output and the refined meshes.
fn refine_spheres(b_centre: [f64; 3], extra: &[&str]) -> (std::process::Output, Vec<TriMesh>) {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    write_obj(&icosphere([0.0; 3], 0.03, 3), Path::new(&p("a.obj")));
    write_obj(&icosphere(b_centre, 0.03, 3), Path::new(&p("b.obj")));
    let (inputs, outputs) = (format!("{},{}", p("a.obj"), p("b.obj")), format!("{},{}", p("a_ref.obj"), p("b_ref.obj")));
    let out = synthgen(&[&["refine", "--in", &inputs, "--out", &outputs], extra].concat());
    (out, ["a_ref.obj", "b_ref.obj"].iter().map(|name| read_obj(Path::new(&p(name)))).collect())
}

#[test]
fn refine_exits_with_3_and_still_writes_the_meshes_when_they_still_penetrate() {
    // Pulling these apart moves vertices millimetres; half a millimetre is allowed.
    let (out, refined) = refine_spheres([0.045, 0.0, 0.01], &["--max-displacement", "0.0005"]);
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.status.code(), Some(3), "stdout: {stdout}\nstderr: {stderr}");
    assert!(stdout.contains("distortion bound reached"), "{stdout}");
    assert!(stderr.contains("still penetrate") && stderr.contains("--max-displacement"), "{stderr}");
    let inputs = [icosphere([0.0; 3], 0.03, 3), icosphere([0.045, 0.0, 0.01], 0.03, 3)];
    for (input, mesh) in inputs.iter().zip(&refined) {
        assert_eq!(mesh.positions.len(), input.positions.len());
        let moved = |(p, q): (&[f32; 3], &[f32; 3])| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>().sqrt();
        let worst = input.positions.iter().zip(&mesh.positions).map(moved).fold(0.0, f32::max);
        assert!(worst <= 0.0005 + 1e-6, "a vertex moved {worst} m");
    }
    assert!(CollisionMetrics::measure(&refined, &[]).unwrap().penetrating_vertices() > 0);
}

#[test]
fn refine_moves_grossly_overlapping_meshes_apart_rigidly_and_reports_by_how_much() {
    // Centres 5 mm apart: the spheres share 99 cm³.
    let (out, refined) = refine_spheres([0.005, 0.0, 0.0], &["--json"]);
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let separation = &report["separations"][0];
    assert!(separation["shared_cm3"].as_f64().unwrap() > 90.0, "{report}");
    let t: Vec<f64> = separation["translation"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    // Along the centre line, to within a few millimetres of touching (6 cm apart).
    assert!(t[0] > 0.045 && t[0] < 0.06 && t[1].abs() < 0.01 && t[2].abs() < 0.01, "{report}");
    assert_eq!(report["translations"][1][0].as_f64().unwrap(), t[0] / 2.0, "{report}");
    assert!(report["converged"].as_bool().unwrap(), "{report}");
    assert_eq!(CollisionMetrics::measure(&refined, &[]).unwrap().penetrating_vertices(), 0);
}
