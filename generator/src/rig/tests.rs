//! Rig files, validation, presets and rig poses.

use std::error::Error;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use super::file::{load_rig_file, RigFileError};
use super::presets::RigLookupError;
use super::*;

/// A valid two-camera rig file; each bad-file test breaks one thing in it.
const GOOD_TOML: &str = r#"
name = "test-rig"
mounting = "head_mounted"

[[cameras]]
name = "left"
model = "pinhole"
[cameras.intrinsics]
fx = 260.0
fy = 260.0
cx = 319.5
cy = 239.5
width = 640
height = 480
[cameras.rig_from_camera]
rotation = [[1.0, 0.0, 0.0], [0.0, 0.9397, -0.3420], [0.0, 0.3420, 0.9397]]
translation = [-0.04, 0.0, 0.0]

[[cameras]]
name = "right"
model = "fisheye_equidistant"
[cameras.intrinsics]
fx = 244.46
fy = 244.46
cx = 319.5
cy = 319.5
width = 640
height = 640
fov_max_deg = 150.0
[cameras.rig_from_camera]
rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
translation = [0.04, 0.0, 0.0]
"#;

/// Writes `text` to `name` in a fresh directory; the directory lives as long as the guard.
fn write(name: &str, text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

/// The error and all its causes, as `main` prints them.
fn chain(err: &dyn Error) -> String {
    let mut text = err.to_string();
    let mut source = err.source();
    while let Some(cause) = source {
        text.push_str("\n  caused by: ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

/// Loads `GOOD_TOML` with `from` replaced by `to` (which must occur) and returns the error.
fn load_broken(from: &str, to: &str) -> (RigFileError, String, PathBuf) {
    assert!(GOOD_TOML.contains(from), "test bug: `{from}` not in the good file");
    let (_dir, path) = write("broken.toml", &GOOD_TOML.replacen(from, to, 1));
    let err = load_rig_file(&path).expect_err("the broken file must be rejected");
    let text = chain(&err);
    assert!(text.contains(&path.display().to_string()), "error does not name the file:\n{text}");
    (err, text, path)
}

/// Asserts that a broken file is rejected as an invalid field of `camera` and that the message
/// names the camera, the field and `expect`.
fn assert_field_error(from: &str, to: &str, camera: &str, field: &str, expect: &str) {
    let (err, text, _path) = load_broken(from, to);
    match &err {
        RigFileError::Invalid { source: InvalidRig::Field { camera: c, field: f, .. }, .. } => {
            assert_eq!((c.as_str(), *f), (camera, field), "{text}");
        }
        other => panic!("expected an invalid field, got {other:?}\n{text}"),
    }
    for needle in [&format!("camera `{camera}`"), &format!("field `{field}`"), expect] {
        assert!(text.contains(needle), "message lacks `{needle}`:\n{text}");
    }
}

#[test]
fn the_good_file_loads_in_toml_and_json() {
    let (_dir, path) = write("good.toml", GOOD_TOML);
    let rig = load_rig_file(&path).unwrap();
    assert_eq!(rig.name(), "test-rig");
    assert_eq!(rig.cameras().len(), 2);
    assert_eq!(rig.cameras()[1].model(), CameraModel::FisheyeEquidistant { fov_max_deg: 150.0 });
    // The four-decimal rotation was snapped to an exact rotation.
    let r = rig.cameras()[0].rig_from_camera().rotation.to_rotation_matrix().into_inner();
    assert!((r.transpose() * r - nalgebra::Matrix3::identity()).abs().max() < 1e-12);
    assert!((r[(1, 1)] - 0.9397).abs() < 1e-4 && (r[(2, 1)] - 0.3420).abs() < 1e-4, "{r}");

    let json = serde_json::to_string_pretty(&rig).unwrap();
    let (_dir, json_path) = write("good.json", &json);
    assert_rigs_equal(&load_rig_file(&json_path).unwrap(), &rig);
}

/// Rigs are equal up to the rounding of poses in their file form (12 decimals).
fn assert_rigs_equal(a: &Rig, b: &Rig) {
    assert_eq!((a.name(), a.mounting(), a.cameras().len()), (b.name(), b.mounting(), b.cameras().len()));
    for (a, b) in a.cameras().iter().zip(b.cameras()) {
        assert_eq!((a.name(), a.model(), a.intrinsics()), (b.name(), b.model(), b.intrinsics()));
        let difference = (a.rig_from_camera().to_homogeneous() - b.rig_from_camera().to_homogeneous()).abs().max();
        assert!(difference < 1e-11, "{}: poses differ by {difference}", a.name());
    }
}

#[test]
fn non_finite_values_are_rejected() {
    assert_field_error("fx = 260.0", "fx = nan", "left", "intrinsics.fx", "finite");
    assert_field_error("cy = 239.5", "cy = inf", "left", "intrinsics.cy", "finite");
    assert_field_error("translation = [0.04, 0.0, 0.0]", "translation = [0.04, -inf, 0.0]", "right", "rig_from_camera.translation", "finite");
    assert_field_error(
        "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]",
        "rotation = [[nan, 0.0, 0.0], [0.0, 1.0, 0.0]",
        "right",
        "rig_from_camera.rotation",
        "finite",
    );
}

#[test]
fn non_positive_focal_lengths_are_rejected() {
    assert_field_error("fx = 260.0", "fx = 0.0", "left", "intrinsics.fx", "must be > 0");
    assert_field_error("fy = 244.46", "fy = -244.46", "right", "intrinsics.fy", "got -244.46");
}

#[test]
fn principal_points_outside_the_image_are_rejected() {
    assert_field_error("cx = 319.5", "cx = 640.0", "left", "intrinsics.cx", "outside the image");
    assert_field_error("cy = 239.5", "cy = -0.6", "left", "intrinsics.cy", "[-0.5, 479.5]");
}

#[test]
fn zero_resolutions_are_rejected() {
    assert_field_error("width = 640", "width = 0", "left", "intrinsics.width", "at least 1 pixel");
    assert_field_error("height = 640", "height = 0", "right", "intrinsics.height", "at least 1 pixel");
}

#[test]
fn rotations_that_are_not_rotations_are_rejected() {
    assert_field_error(
        "[[1.0, 0.0, 0.0], [0.0, 0.9397, -0.3420]",
        "[[1.0, 0.2, 0.0], [0.0, 0.9397, -0.3420]",
        "left",
        "rig_from_camera.rotation",
        "not orthonormal",
    );
    assert_field_error(
        "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
        "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]",
        "right",
        "rig_from_camera.rotation",
        "reflection",
    );
}

#[test]
fn unknown_models_are_rejected_with_a_suggestion() {
    assert_field_error(
        r#"model = "fisheye_equidistant""#,
        r#"model = "fisheye_equidistent""#,
        "right",
        "model",
        "did you mean `fisheye_equidistant`?",
    );
    assert_field_error(r#"model = "pinhole""#, r#"model = "kannala_brandt""#, "left", "model", "expected one of: pinhole");
}

#[test]
fn fisheye_field_of_view_is_required_valid_and_fisheye_only() {
    assert_field_error("fov_max_deg = 150.0\n", "", "right", "intrinsics.fov_max_deg", "is required");
    assert_field_error("fov_max_deg = 150.0", "fov_max_deg = 400.0", "right", "intrinsics.fov_max_deg", "(0, 360]");
    assert_field_error("height = 480\n", "height = 480\nfov_max_deg = 90.0\n", "left", "intrinsics.fov_max_deg", "only meaningful");
}

#[test]
fn duplicate_camera_names_are_rejected() {
    let (err, text, _) = load_broken(r#"name = "right""#, r#"name = "left""#);
    assert!(
        matches!(&err, RigFileError::Invalid { source: InvalidRig::DuplicateCamera { name, first: 0, second: 1 }, .. } if name == "left"),
        "{text}"
    );
    assert!(text.contains("camera name `left` is used by cameras 0 and 1"), "{text}");
}

#[test]
fn unusable_camera_names_are_rejected_by_index() {
    assert_field_error(r#"name = "right""#, r#"name = "right eye""#, "#1", "name", "`right eye` is not a usable camera name");
}

#[test]
fn empty_rigs_are_rejected() {
    let (_dir, path) = write("empty.toml", "name = \"nothing\"\nmounting = \"static\"\ncameras = []\n");
    let err = load_rig_file(&path).unwrap_err();
    let text = chain(&err);
    assert!(matches!(&err, RigFileError::Invalid { source: InvalidRig::NoCameras { .. }, .. }), "{text}");
    assert!(text.contains(&path.display().to_string()) && text.contains("rig `nothing` has no cameras"), "{text}");
}

#[test]
fn syntax_errors_unknown_fields_and_formats_name_the_file() {
    let (err, text, _) = load_broken("fx = 260.0", "fxx = 260.0");
    assert!(matches!(err, RigFileError::Toml { .. }), "{text}");
    assert!(text.contains("fxx"), "the unknown field is not named:\n{text}");

    let (err, text, _) = load_broken(r#"mounting = "head_mounted""#, r#"mounting = "helmet""#);
    assert!(matches!(err, RigFileError::Toml { .. }) && text.contains("helmet") && text.contains("head_mounted"), "{text}");

    let (_dir, path) = write("rig.json", "{\"name\": \"x\", ");
    let err = load_rig_file(&path).unwrap_err();
    assert!(matches!(err, RigFileError::Json { .. }) && chain(&err).contains("rig.json"), "{}", chain(&err));

    let (_dir, path) = write("rig.yaml", GOOD_TOML);
    let err = load_rig_file(&path).unwrap_err();
    assert!(matches!(err, RigFileError::UnknownFormat { .. }) && chain(&err).contains(".toml or .json"), "{}", chain(&err));

    let missing = Path::new("/nonexistent/dir/rig.toml");
    let err = load_rig_file(missing).unwrap_err();
    assert!(matches!(err, RigFileError::Read { .. }) && chain(&err).contains("/nonexistent/dir/rig.toml"), "{}", chain(&err));
}

#[test]
fn presets_are_valid_and_survive_the_file_formats() {
    assert_eq!(presets()[0].name, DEFAULT_PRESET);
    for preset in presets() {
        let rig = preset.rig();
        assert_eq!(rig.name(), preset.name);
        // Presets are built directly; validating their file form proves they are valid.
        let revalidated = RigSpec::from(rig.clone()).validate().unwrap_or_else(|e| panic!("{}: {e}", preset.name));
        assert_rigs_equal(&revalidated, &rig);
        let toml_text = toml::to_string_pretty(&rig).unwrap();
        let json_text = serde_json::to_string(&rig).unwrap();
        for (file, text) in [("rig.toml", toml_text), ("rig.json", json_text)] {
            let (_dir, path) = write(file, &text);
            let loaded = load_rig_file(&path).unwrap_or_else(|e| panic!("{}: {}", preset.name, chain(&e)));
            assert_rigs_equal(&loaded, &rig);
        }
    }
}

#[test]
fn preset_counts_and_models_match_their_descriptions() {
    let counts: Vec<_> = presets().iter().map(|p| (p.name, p.rig().cameras().len(), p.rig().mounting())).collect();
    assert_eq!(
        counts,
        [("stereo-headset", 2, Mounting::HeadMounted), ("quad-headset", 4, Mounting::HeadMounted), ("studio-18", 18, Mounting::Static)]
    );
    assert!(preset("quad-headset").unwrap().cameras().iter().all(|c| matches!(c.model(), CameraModel::FisheyeEquidistant { .. })));
    let stereo = preset("stereo-headset").unwrap();
    let baseline = stereo.cameras()[1].rig_from_camera().translation.vector - stereo.cameras()[0].rig_from_camera().translation.vector;
    assert!((0.06..=0.10).contains(&baseline.norm()), "baseline {}", baseline.norm());
}

/// Whether a camera of a rig sees a world point: in front/inside its model and on the image.
fn sees(rig: &Rig, camera: &Camera, world_from_head: &Isometry3<f64>, point: &Point3<f64>) -> bool {
    let camera_from_world = rig.world_from_camera(camera, world_from_head).inverse();
    project(camera, &(camera_from_world * point)).is_some_and(|px| camera.intrinsics().contains(&px))
}

#[test]
fn both_stereo_cameras_see_a_point_40_cm_in_front_of_the_head() {
    let rig = preset(DEFAULT_PRESET).unwrap();
    let in_front = Point3::new(0.0, 0.0, 0.4);
    let moved_head = Isometry3::from_parts(Translation3::new(0.1, -1.6, 0.3), UnitQuaternion::from_euler_angles(0.2, 0.4, -0.1));
    for world_from_head in [Isometry3::identity(), moved_head] {
        for camera in rig.cameras() {
            assert!(sees(&rig, camera, &world_from_head, &(world_from_head * in_front)), "{} misses it", camera.name());
        }
    }
    // And a point behind the head is seen by neither.
    for camera in rig.cameras() {
        assert!(!sees(&rig, camera, &Isometry3::identity(), &Point3::new(0.0, 0.0, -0.4)));
    }
}

#[test]
fn stereo_cameras_cover_the_hand_workspace() {
    // Hands at work: 20–70 cm in front, from eye level to 35 cm below, 25 cm to either side.
    let rig = preset(DEFAULT_PRESET).unwrap();
    for x in [-0.25, 0.0, 0.25] {
        for y in [0.0, 0.15, 0.35] {
            for z in [0.3, 0.5, 0.7] {
                let p = Point3::new(x, y, z);
                for camera in rig.cameras() {
                    assert!(sees(&rig, camera, &Isometry3::identity(), &p), "{} misses {p}", camera.name());
                }
            }
        }
    }
}

#[test]
fn quad_front_cameras_see_ahead_and_side_cameras_see_their_side() {
    let rig = preset("quad-headset").unwrap();
    let id = Isometry3::identity();
    for name in ["front-left", "front-right"] {
        assert!(sees(&rig, rig.camera(name).unwrap(), &id, &Point3::new(0.0, 0.0, 0.4)), "{name}");
    }
    assert!(sees(&rig, rig.camera("side-left").unwrap(), &id, &Point3::new(-0.3, 0.3, 0.2)));
    assert!(sees(&rig, rig.camera("side-right").unwrap(), &id, &Point3::new(0.3, 0.3, 0.2)));
    assert!(!sees(&rig, rig.camera("side-right").unwrap(), &id, &Point3::new(-0.4, 0.0, 0.0)), "sees across the head");
}

#[test]
fn studio_cameras_are_static_and_aim_at_the_workspace() {
    let rig = preset("studio-18").unwrap();
    let centre = Point3::from(presets::STUDIO_WORKSPACE_CENTRE);
    let moved_head = Isometry3::translation(0.5, 0.0, 0.0);
    for camera in rig.cameras() {
        // Static: the head pose does not move the camera.
        assert_eq!(rig.world_from_camera(camera, &moved_head), *camera.rig_from_camera());
        let p = camera.rig_from_camera().inverse() * centre;
        let distance = p.coords.norm();
        assert!((0.45..=1.0).contains(&distance), "{}: {distance} m", camera.name());
        let px = project(camera, &p).unwrap();
        let k = camera.intrinsics();
        assert!((px.x - k.cx).abs() < 1e-9 && (px.y - k.cy).abs() < 1e-9, "{}: centre at {px}", camera.name());
        // A 30 cm cube around the centre (two hands at work) is in every view.
        for corner in 0..8 {
            let offset = nalgebra::Vector3::new(
                if corner & 1 == 0 { -0.15 } else { 0.15 },
                if corner & 2 == 0 { -0.15 } else { 0.15 },
                if corner & 4 == 0 { -0.15 } else { 0.15 },
            );
            assert!(sees(&rig, camera, &moved_head, &(centre + offset)), "{} misses corner {offset}", camera.name());
        }
    }
}

#[test]
fn head_mounted_cameras_move_with_the_head() {
    let rig = preset(DEFAULT_PRESET).unwrap();
    let left = &rig.cameras()[0];
    let world_from_head = Isometry3::from_parts(Translation3::new(1.0, 2.0, 3.0), UnitQuaternion::from_euler_angles(0.0, 1.0, 0.0));
    let world_from_camera = rig.world_from_camera(left, &world_from_head);
    // The camera centre is at the head-frame position of the camera, carried into the world.
    let centre_in_head = Point3::from(left.rig_from_camera().translation.vector);
    assert!((world_from_camera * Point3::origin() - world_from_head * centre_in_head).norm() < 1e-12);
}

#[test]
fn lookups_suggest_the_closest_preset() {
    for (typo, expected) in [("stereo", "stereo-headset"), ("studio18", "studio-18"), ("quad_headset", "quad-headset")] {
        let err = resolve(typo).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, RigLookupError::UnknownPreset { suggestion: Some(s), .. } if s == expected), "{typo}: {text}");
        assert!(text.contains(&format!("did you mean `{expected}`?")) && text.contains("stereo-headset, quad-headset, studio-18"), "{text}");
    }
    assert!(matches!(preset("xyzzy"), Err(RigLookupError::UnknownPreset { suggestion: None, .. })));
}

#[test]
fn resolve_reads_files_and_presets() {
    assert_eq!(resolve("studio-18").unwrap().name(), "studio-18");
    let (_dir, path) = write("mine.toml", GOOD_TOML);
    assert_eq!(resolve(path.to_str().unwrap()).unwrap().name(), "test-rig");
    // A path with a rig extension that does not exist is a file error, not an unknown preset.
    assert!(matches!(resolve("missing-rig.toml"), Err(RigLookupError::File(RigFileError::Read { .. }))));
}

#[test]
fn a_scaled_rig_projects_to_the_scaled_pixels() {
    let rig = resolve("quad-headset").unwrap();
    let small = rig.scaled(0.25).unwrap();
    for (a, b) in rig.cameras().iter().zip(small.cameras()) {
        let (ka, kb) = (a.intrinsics(), b.intrinsics());
        assert_eq!((kb.width, kb.height), (ka.width / 4, ka.height / 4));
        let p = Point3::new(0.05, 0.1, 0.4);
        if let (Some(pa), Some(pb)) = (project(a, &p), project(b, &p)) {
            // Corner-origin coordinates scale: (u + 0.5) · s − 0.5.
            assert!(((pa.x + 0.5) * 0.25 - 0.5 - pb.x).abs() < 1e-9 && ((pa.y + 0.5) * 0.25 - 0.5 - pb.y).abs() < 1e-9);
        }
    }
    assert!(rig.scaled(0.0).is_err() && rig.scaled(f64::NAN).is_err());
}
