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
    let (models, _) = tobj::load_obj(path, &tobj::LoadOptions { triangulate: true, ..Default::default() }).unwrap();
    let m = &models[0].mesh;
    TriMesh::new(
        m.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
        m.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
    )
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
