//! `synthgen model` end to end on a dataset `synthgen render` made (real pixels, tiny):
//! parameter counts on the real templates, a few training steps, a resumed run, evaluation.

use std::path::Path;
use std::process::Command;

fn synthgen(args: &[&str], paths: &[&Path]) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).args(paths).output().unwrap();
    assert!(output.status.success(), "synthgen {args:?} failed:\n{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stdout).into_owned()
}

#[test]
fn the_model_trains_resumes_and_evaluates_on_a_rendered_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    synthgen(&["render", "--frames", "4", "--sequence-length", "2", "--scale", "0.1", "--samples", "1", "--no-denoise", "--out"], &[&data]);
    synthgen(&["index"], &[&data]);

    let summary = synthgen(&["model", "summary", "--data"], &[&data]);
    assert!(summary.contains("backbone") && summary.contains("23.51M") && summary.contains("total"), "{summary}");

    let train = ["model", "train", "--batch-size", "2", "--image-size", "64", "--backbone", "resnet18", "--checkpoint-every", "1"];
    let with = |steps: &'static str| -> Vec<&'static str> { train.iter().copied().chain(["--steps", steps, "--data"]).collect() };
    synthgen(&with("2"), &[&data, Path::new("--out"), &run]);
    // A second call continues the run: one more step, logged after the first two.
    synthgen(&with("3"), &[&data, Path::new("--out"), &run]);
    let log = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let steps: Vec<u64> = log.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [1, 2, 3]);

    let report: serde_json::Value = serde_json::from_str(&synthgen(&["model", "eval", "--batch-size", "3", "--data"], &[&data, Path::new("--run"), &run])).unwrap();
    assert_eq!(report["samples"], 4);
    let mpve = report["mpve_mm"].as_f64().unwrap();
    assert!(mpve.is_finite() && mpve > 0.0, "{report}");
}
