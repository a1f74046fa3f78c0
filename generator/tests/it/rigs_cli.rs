//! `synthgen rigs`: a preset printed by `show` is a rig file that `show` reads back unchanged,
//! and bad input fails with a message that says what to do.

use std::process::Command;

fn synthgen(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).output().expect("run synthgen")
}

fn stdout(args: &[&str]) -> String {
    let out = synthgen(args);
    assert!(out.status.success(), "synthgen {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn list_names_every_preset_and_the_default() {
    let text = stdout(&["rigs", "list"]);
    assert!(text.contains("stereo-headset (default)"), "{text}");
    for needle in ["quad-headset", "studio-18", "fisheye_equidistant", "640x480", "cam18"] {
        assert!(text.contains(needle), "`{needle}` missing:\n{text}");
    }
}

#[test]
fn a_shown_preset_is_a_rig_file_that_reads_back_the_same() {
    let dir = tempfile::tempdir().unwrap();
    for preset in ["stereo-headset", "quad-headset", "studio-18"] {
        let toml_text = stdout(&["rigs", "show", preset]);
        let json_text = stdout(&["rigs", "show", preset, "--json"]);
        let toml_path = dir.path().join(format!("{preset}.toml"));
        let json_path = dir.path().join(format!("{preset}.json"));
        std::fs::write(&toml_path, &toml_text).unwrap();
        std::fs::write(&json_path, &json_text).unwrap();
        assert_eq!(stdout(&["rigs", "show", toml_path.to_str().unwrap()]), toml_text, "{preset} via TOML");
        assert_eq!(stdout(&["rigs", "show", json_path.to_str().unwrap(), "--json"]), json_text, "{preset} via JSON");
    }
}

#[test]
fn blender_settings_are_printed_for_every_camera() {
    let value: serde_json::Value = serde_json::from_str(&stdout(&["rigs", "show", "quad-headset", "--blender"])).unwrap();
    let cameras = value.as_array().unwrap();
    assert_eq!(cameras.len(), 4);
    for camera in cameras {
        assert_eq!(camera["blender"]["data"]["type"], "PANO");
        assert_eq!(camera["blender"]["data"]["panorama_type"], "FISHEYE_EQUIDISTANT");
    }
}

#[test]
fn unknown_presets_and_bad_files_fail_with_a_useful_message() {
    let out = synthgen(&["rigs", "show", "studio"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("did you mean `studio-18`?"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = stdout(&["rigs", "show", "stereo-headset"]).replacen("fx = 260.0", "fx = -1.0", 1);
    std::fs::write(&bad, text).unwrap();
    let out = synthgen(&["rigs", "show", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    for needle in [bad.to_str().unwrap(), "camera `left`", "field `intrinsics.fx`", "must be > 0"] {
        assert!(err.contains(needle), "`{needle}` missing:\n{err}");
    }
}
