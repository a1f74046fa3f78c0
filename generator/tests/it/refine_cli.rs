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
