//! `synthgen model` end to end on a dataset `synthgen render` made (real pixels, tiny):
//! parameter counts on the real templates, a few training steps, a resumed run, the loss
//! curve, evaluation (with MPJPE and refinement) and inference from image files.

use std::path::Path;
use std::process::Command;

fn synthgen(args: &[&str], paths: &[&Path]) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).args(paths).output().unwrap();
    assert!(output.status.success(), "synthgen {args:?} failed:\n{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// stderr of a call that must fail.
fn synthgen_fails(args: &[&str], paths: &[&Path]) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).args(paths).output().unwrap();
    assert!(!output.status.success(), "synthgen {args:?} succeeded");
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn a_missing_run_is_named_and_its_cause_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("missing");
    let stderr = synthgen_fails(&["model", "infer", "--images", "a.png", "--out", "hands.obj", "--run"], &[&run]);
    assert!(stderr.contains(&*run.to_string_lossy()), "{stderr}");
    assert_eq!(stderr.matches("No such file or directory").count(), 1, "the cause is in the message or in the chain, never both:\n{stderr}");
}

#[test]
fn a_printed_configuration_reads_back_and_bad_fields_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let printed = synthgen(&["model", "config", "--model", "metro-max", "--backbone", "resnet18", "--image-size", "96"], &[]);
    let value: toml::Value = toml::from_str(&printed).unwrap();
    assert_eq!(value["image_size"].as_integer(), Some(96));
    assert_eq!(value["model"]["architecture"].as_str(), Some("metro"));
    assert_eq!(value["model"]["pooling"].as_str(), Some("max"));
    assert_eq!(value["model"]["backbone"].as_str(), Some("resnet18"));

    let file = dir.path().join("metro.toml");
    std::fs::write(&file, &printed).unwrap();
    assert_eq!(synthgen(&["model", "config", "--config"], &[&file]), printed);

    // A misspelt field is an error, not a silently ignored line.
    let typo = dir.path().join("typo.toml");
    std::fs::write(&typo, printed.replace("dropout = ", "dropuot = ")).unwrap();
    let stderr = synthgen_fails(&["model", "config", "--config"], &[&typo]);
    assert!(stderr.contains("typo.toml") && stderr.contains("dropuot"), "{stderr}");

    let small = dir.path().join("small.toml");
    std::fs::write(&small, printed.replace("image_size = 96", "image_size = 50")).unwrap();
    let stderr = synthgen_fails(&["model", "train", "--data", "unused", "--out", "unused", "--config"], &[&small]);
    assert!(stderr.contains("small.toml") && stderr.contains("image_size = 50") && stderr.contains("multiple of 32"), "{stderr}");

    // The configurations of scripts/results-table stay readable as the config types change.
    let table = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/results-table");
    for model in ["ours", "ours-no-filter", "parametric", "metro-max"] {
        synthgen(&["model", "config", "--config"], &[&table.join(format!("{model}.toml"))]);
    }
    // Its "ours" is the cpu-small preset, so the table measures what the preset trains.
    let ours = synthgen(&["model", "config", "--config"], &[&table.join("ours.toml")]);
    assert_eq!(ours, synthgen(&["model", "config", "--preset", "cpu-small"], &[]));

    // GroupNorm (cpu-small's) trains from scratch: ImageNet weights (batch norm) are refused
    // before any data is read.
    let group = dir.path().join("group.toml");
    let ours = synthgen(&["model", "config", "--preset", "cpu-small"], &[]);
    assert!(ours.contains("norm = \"group\""), "{ours}");
    std::fs::write(&group, ours).unwrap();
    let stderr = synthgen_fails(&["model", "train", "--data", "unused", "--out", "unused", "--pretrained", "imagenet", "--config"], &[&group]);
    assert!(stderr.contains("batch norm") && stderr.contains("norm = \"group\""), "{stderr}");

    // The file replaces the flags: giving both is refused.
    let stderr = synthgen_fails(&["model", "config", "--batch-size", "4", "--config"], &[&file]);
    assert!(stderr.contains("--batch-size") && stderr.contains("--config"), "{stderr}");
}

#[test]
fn the_model_trains_resumes_and_evaluates_on_a_rendered_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    synthgen(&["render", "--frames", "4", "--sequence-length", "2", "--scale", "0.1", "--samples", "1", "--no-denoise", "--out"], &[&data]);
    synthgen(&["index"], &[&data]);

    let summary = synthgen(&["model", "summary", "--data"], &[&data]);
    assert!(summary.contains("backbone") && summary.contains("23.51M") && summary.contains("total"), "{summary}");
    // Without --data: the embedded hands, which a default render writes as its templates.
    assert_eq!(synthgen(&["model", "summary"], &[]), summary);

    let config = dir.path().join("model.toml");
    std::fs::write(&config, synthgen(&["model", "config", "--batch-size", "2", "--image-size", "64", "--backbone", "resnet18"], &[])).unwrap();
    let train = |steps: &str, config: &Path| {
        synthgen(
            &["model", "train", "--checkpoint-every", "1", "--steps", steps, "--data"],
            &[&data, Path::new("--out"), &run, Path::new("--config"), config],
        )
    };
    train("2", &config);
    // A second call continues the run: one more step, logged after the first two.
    train("3", &config);
    let log = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let logged: Vec<serde_json::Value> = log.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(logged.iter().map(|m| m["step"].as_u64().unwrap()).collect::<Vec<_>>(), [1, 2, 3]);
    assert!(logged.iter().all(|m| m["seconds"].as_f64().unwrap() > 0.0), "{log}");
    // A run killed after step 4 but before its checkpoint logged a step it takes again on resume:
    // the log keeps the resumed run's record alone.
    let stale = log.lines().last().unwrap().replacen("\"step\":3", "\"step\":4", 1);
    std::fs::write(run.join("metrics.jsonl"), format!("{log}{stale}\n")).unwrap();
    train("4", &config);
    let log = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let steps: Vec<u64> = log.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [1, 2, 3, 4], "{log}");
    assert!(!log.ends_with(&format!("{stale}\n")), "the stale step-4 record is gone: {log}");
    // Resuming with another configuration is refused rather than silently ignored.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, std::fs::read_to_string(&config).unwrap().replace("learning_rate = 0.0001", "learning_rate = 0.001")).unwrap();
    let stderr = synthgen_fails(&["model", "train", "--steps", "5", "--data"], &[&data, Path::new("--out"), &run, Path::new("--config"), &other]);
    assert!(stderr.contains("other.toml") && stderr.contains("differs"), "{stderr}");

    let report: serde_json::Value =
        serde_json::from_str(&synthgen(&["model", "eval", "--batch-size", "3", "--data"], &[&data, Path::new("--run"), &run])).unwrap();
    assert_eq!(report["samples"], 4);
    assert_eq!(report["frame"], "rig", "{report}");
    for metrics in [&report, &report["mean_mesh"]] {
        for field in ["mpve_mm", "mpve_left_mm", "mpve_right_mm", "pa_mpvpe_mm", "centred_mpve_mm", "mpjpe_mm"] {
            let value = metrics[field].as_f64().unwrap_or(f64::NAN);
            assert!(value.is_finite() && value > 0.0, "{field}: {report}");
        }
        let axes = metrics["centroid_error_mm"].as_array().map(|a| a.iter().filter_map(|v| v.as_f64()).collect::<Vec<_>>());
        assert!(axes.as_ref().is_some_and(|a| a.len() == 3 && a.iter().all(|v| v.is_finite() && *v >= 0.0)), "{report}");
    }
    assert!(report.get("refined").is_none(), "{report}");
    let curve = image::open(run.join("loss.png")).unwrap();
    assert_eq!((curve.width(), curve.height()), (960, 540));

    // Three steps from the mean mesh: hand-sized meshes, which `--refine` refines and measures.
    let refined: serde_json::Value = serde_json::from_str(&synthgen(
        &["model", "eval", "--limit", "1", "--refine", "--refine-iterations", "5", "--voxel-cm", "0.5", "--data"],
        &[&data, Path::new("--run"), &run],
    ))
    .unwrap();
    assert_eq!(refined["samples"], 1);
    assert_eq!(refined["refined"]["skipped"], 0, "{refined}");
    assert!(refined["refined"]["mpve_mm"].as_f64().is_some_and(f64::is_finite), "{refined}");

    // Inference from the first sample's two camera images.
    let mut reader = dataset_spec::ShardReader::open(&dataset_spec::shard_path(&data, 0)).unwrap();
    let sample = reader.next().unwrap().unwrap();
    let images: Vec<_> = (0..2u8).map(|c| dir.path().join(format!("cam{c}.png"))).collect();
    for (c, path) in images.iter().enumerate() {
        sample.rgb(c as u8).unwrap().save(path).unwrap();
    }
    let obj = dir.path().join("hands.obj");
    synthgen(
        &["model", "infer", "--refine", "--refine-iterations", "5", "--run"],
        &[&run, Path::new("--images"), &images[0], &images[1], Path::new("--out"), &obj],
    );
    let text = std::fs::read_to_string(&obj).unwrap();
    let objects: Vec<&str> = text.lines().filter(|l| l.starts_with("o ")).collect();
    assert_eq!(objects, ["o left", "o right"]);
    assert_eq!(text.lines().filter(|l| l.starts_with("v ")).count(), 2 * 4023);
    assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), 2 * 8016);
    // The right hand's faces index its own vertices, after the left hand's 4023.
    let right_faces: Vec<u32> = text
        .lines()
        .skip_while(|l| *l != "o right")
        .filter_map(|l| l.strip_prefix("f "))
        .flat_map(|f| f.split(' ').map(|i| i.parse::<u32>().unwrap()))
        .collect();
    assert!(right_faces.iter().all(|&i| (4024..=8046).contains(&i)), "right-hand faces outside 4024..=8046");
    // The network takes each view's image position: one image per camera, no fewer.
    let stderr = synthgen_fails(&["model", "infer", "--run"], &[&run, Path::new("--images"), &images[0], Path::new("--out"), &obj]);
    assert!(stderr.contains("1 image file(s) given") && stderr.contains("(2)"), "{stderr}");
    // A network laid out for four views refuses the two-camera dataset before training.
    let four = dir.path().join("four.toml");
    std::fs::write(&four, std::fs::read_to_string(&config).unwrap().replace("views = 2", "views = 4")).unwrap();
    let stderr = synthgen_fails(
        &["model", "train", "--steps", "1", "--data"],
        &[&data, Path::new("--out"), &dir.path().join("four"), Path::new("--config"), &four],
    );
    assert!(stderr.contains("2 cameras") && stderr.contains("takes 4 views") && stderr.contains("`views = 2`"), "{stderr}");
    assert!(!dir.path().join("four").join("state.json").exists(), "nothing resumable is left");

    // A run from before the rig frame (its state.json has no format) is refused, saying why
    // and what to do, by every command that reads runs.
    std::fs::write(run.join("state.json"), r#"{"step": 3}"#).unwrap();
    let stderr = synthgen_fails(&["model", "eval", "--data"], &[&data, Path::new("--run"), &run]);
    assert!(stderr.contains("run format 1") && stderr.contains("rig frame") && stderr.contains("train a new run"), "{stderr}");
    let stderr = synthgen_fails(&["model", "train", "--steps", "5", "--data"], &[&data, Path::new("--out"), &run]);
    assert!(stderr.contains("run format 1"), "{stderr}");
    // A GPU backend this binary was built without names the feature to build with.
    let stderr = synthgen_fails(&["model", "eval", "--device", "cuda", "--data"], &[&data, Path::new("--run"), &run]);
    assert!(stderr.contains("--features cuda"), "{stderr}");
}

/// The network learns: a tiny configuration trained on four rendered frames of four sequences
/// (so that the hands lie in four different places) memorises them, its MPVE on them a small
/// fraction of the mean mesh's. Before the rig-frame targets, the offsets from the mean mesh
/// and the decoder initialised as up-sampling, the network could not beat the mean mesh.
#[test]
fn a_tiny_network_memorises_a_handful_of_frames() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    synthgen(
        &["render", "--frames", "4", "--sequence-length", "1", "--scale", "0.1", "--samples", "1", "--no-denoise", "--seed", "3", "--out"],
        &[&data],
    );
    synthgen(&["index"], &[&data]);
    let steps = 150;
    // The preset's tiny network with BatchNorm at 64 px and the last stage strided, the
    // batch holding every frame (batch statistics the same at every step): that tolerates a
    // peak rate ten times the preset's (random batches collapse at it, model/README.md) and so
    // memorises faster than the preset at 128 px (16 mm against the mean mesh's 102 at step
    // 100, 13 at step 150; the preset, 33 mm at step 100, measured without its attention term
    // and its dilated stage); the decay ends with the run. Memorising needs no augmentation.
    let mut config: toml::Value = toml::from_str(&synthgen(&["model", "config", "--preset", "cpu-small"], &[])).unwrap();
    let table = config.as_table_mut().unwrap();
    table.remove("augment");
    table.insert("batch_size".into(), 4.into());
    table.insert("learning_rate".into(), 1e-3.into());
    table.insert("image_size".into(), 64.into());
    table["model"].as_table_mut().unwrap().insert("norm".into(), "batch".into());
    table["model"].as_table_mut().unwrap().insert("dilate_last_stage".into(), false.into());
    table["schedule"].as_table_mut().unwrap().insert("decay_steps".into(), steps.into());
    let file = dir.path().join("tiny.toml");
    std::fs::write(&file, toml::to_string(&config).unwrap()).unwrap();
    synthgen(
        &["model", "train", "--steps", &steps.to_string(), "--checkpoint-every", "1000", "--data"],
        &[&data, Path::new("--out"), &run, Path::new("--config"), &file],
    );

    let report: serde_json::Value = serde_json::from_str(&synthgen(&["model", "eval", "--data"], &[&data, Path::new("--run"), &run])).unwrap();
    let (network, mean_mesh) = (report["mpve_mm"].as_f64().unwrap(), report["mean_mesh"]["mpve_mm"].as_f64().unwrap());
    assert!(mean_mesh > 40.0, "four sequences put the hands far apart: {report}");
    assert!(network <= 0.25 * mean_mesh, "MPVE {network:.1} mm against the mean mesh's {mean_mesh:.1} mm: {report}");
}

#[test]
fn a_hand_of_another_vertex_count_trains_and_evaluates_with_scaled_decoder_levels() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    let hand = crate::hand_files::decimated_right_hand(dir.path(), 1500);
    synthgen(
        &["render", "--frames", "4", "--sequence-length", "1", "--scale", "0.1", "--samples", "1", "--no-denoise", "--seed", "3", "--hand-right"],
        &[&hand, Path::new("--out"), &data],
    );
    synthgen(&["index"], &[&data]);
    let mut config: toml::Value = toml::from_str(&synthgen(&["model", "config", "--preset", "cpu-small"], &[])).unwrap();
    let table = config.as_table_mut().unwrap();
    table.remove("augment");
    table.insert("image_size".into(), 64.into());
    let file = dir.path().join("small.toml");
    std::fs::write(&file, toml::to_string(&config).unwrap()).unwrap();
    let train = ["model", "train", "--steps", "3", "--checkpoint-every", "1000", "--data"];
    // The paper's decoder levels (617, 1234, 2468) need more than 2468 vertices; the error
    // names the field and the same ratios for this mesh.
    let stderr = synthgen_fails(&train, &[&data, Path::new("--out"), &run, Path::new("--config"), &file]);
    assert!(stderr.contains("level_sizes") && stderr.contains("1500 vertices") && stderr.contains("[231, 461, 921]"), "{stderr}");

    let template = config.get_mut("model").and_then(|m| m.get_mut("template")).and_then(|t| t.as_table_mut()).unwrap();
    template.insert("level_sizes".into(), toml::Value::Array([231, 461, 921].map(toml::Value::from).to_vec()));
    std::fs::write(&file, toml::to_string(&config).unwrap()).unwrap();
    synthgen(&train, &[&data, Path::new("--out"), &run, Path::new("--config"), &file]);
    let report: serde_json::Value = serde_json::from_str(&synthgen(&["model", "eval", "--data"], &[&data, Path::new("--run"), &run])).unwrap();
    let (network, mean_mesh) = (report["mpve_mm"].as_f64().unwrap(), report["mean_mesh"]["mpve_mm"].as_f64().unwrap());
    assert!(network.is_finite() && network > 0.0 && mean_mesh > 0.0, "{report}");
}
