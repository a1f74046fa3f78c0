//! `synthgen render` with pixels, end to end through the binary and a real Blender (the
//! same self-provisioned `bpy` as the other render tests), at tiny sizes: the shards hold
//! every member, masks and depth line up with the labels, and a resumed run rewrites a
//! lost shard byte for byte.

use std::path::Path;
use std::process::Command;

use dataset_spec::{Member, RgbFormat, ShardReader};
use synthgen::labels::FrameLabels;

const FRAMES: &str = "4";
const SEQUENCE_LENGTH: &str = "2";

fn render(out: &Path) {
    let output = Command::new(env!("CARGO_BIN_EXE_synthgen"))
        .args(["render", "--frames", FRAMES, "--sequence-length", SEQUENCE_LENGTH, "--scale", "0.2", "--samples", "2", "--no-denoise", "--seed", "5"])
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(output.status.success(), "synthgen render failed:\n{}", String::from_utf8_lossy(&output.stderr));
}

fn shard(out: &Path, sequence: u32) -> std::path::PathBuf {
    out.join("shards").join(format!("seq-{sequence:06}.tar"))
}

#[test]
fn rendered_shards_line_up_with_their_labels_and_resume_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    render(&out);
    let leftovers: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).filter(|n| n.to_string_lossy().starts_with(".render")).collect();
    assert!(leftovers.is_empty(), "scratch directories left behind: {leftovers:?}");

    let (mut keypoints, mut vertices, mut near_mask, mut on_mask, mut depth_ok) = (0, 0, 0, 0, 0);
    for sequence in 0..2 {
        let samples: Vec<_> = ShardReader::open(&shard(&out, sequence)).unwrap().map(Result::unwrap).collect();
        assert_eq!(samples.len(), 2);
        for sample in &samples {
            let members: Vec<Member> = sample.members().map(|(m, _)| m).collect();
            assert_eq!(members, Member::full_set(2, RgbFormat::Png));
            let labels: FrameLabels = sample.labels().unwrap();
            let verts = sample.verts().unwrap();
            for (c, cam) in labels.cameras.iter().enumerate() {
                let c = c as u8;
                let (rgb, mask, depth) = (sample.rgb(c).unwrap(), sample.mask(c).unwrap(), sample.depth(c).unwrap());
                assert_eq!(rgb.dimensions(), (cam.width, cam.height));
                assert_eq!((depth.width, depth.height), (cam.width, cam.height));
                // Depth exactly where the mask has a hand.
                for (m, d) in mask.pixels().zip(&depth.metres) {
                    assert_eq!(m.0[0] == 0, *d == 0.0, "mask {} with depth {d}", m.0[0]);
                }
                let at = |[x, y]: [f64; 2]| (x.floor() as i64, y.floor() as i64);
                let mask_at = |x: i64, y: i64| {
                    (x >= 0 && y >= 0 && x < i64::from(cam.width) && y < i64::from(cam.height)).then(|| mask.get_pixel(x as u32, y as u32).0[0])
                };
                // Within a pixel of the hand's own pixels: silhouette points may fall just off them.
                let near_hand = |x: i64, y: i64, h: usize| {
                    (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (x + dx, y + dy))).any(|(x, y)| mask_at(x, y) == Some(h as u8 + 1))
                };
                for h in 0..2 {
                    for k in 0..21 {
                        if !cam.keypoints_visible[h][k] {
                            continue;
                        }
                        // A visible keypoint lies on its own hand's pixels (within a pixel, at this tiny size).
                        let (x, y) = at(cam.keypoints_2d[h][k].unwrap());
                        assert!(near_hand(x, y, h), "frame {} camera {c}: visible keypoint {k} of hand {h} is off its mask", labels.frame);
                        keypoints += 1;
                    }
                    let t = cam.t_cam_world;
                    for (v, p) in verts[h].iter().enumerate() {
                        if !cam.verts_visible[h][v] {
                            continue;
                        }
                        let p = p.map(f64::from);
                        let z = t[2][0] * p[0] + t[2][1] * p[1] + t[2][2] * p[2] + t[2][3];
                        let [u, w] = [0, 1].map(|r| t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3]);
                        let k = cam.k;
                        let (x, y) = at([k[0][0] * u / z + k[0][2], k[1][1] * w / z + k[1][2]]);
                        vertices += 1;
                        near_mask += usize::from(near_hand(x, y, h));
                        if mask_at(x, y) == Some(h as u8 + 1) {
                            on_mask += 1;
                            let d = depth.metres[(y as u32 * cam.width + x as u32) as usize];
                            depth_ok += usize::from((f64::from(d) - z).abs() < 0.01);
                        }
                    }
                }
            }
        }
    }
    eprintln!(
        "{keypoints} visible keypoints on their masks; of {vertices} visible vertices {near_mask} within a pixel of their hand's mask, \
         {on_mask} on it, {depth_ok} of those with depth within 1 cm"
    );
    assert!(keypoints > 50 && vertices > 1000);
    assert!(near_mask as f64 > 0.99 * vertices as f64, "{near_mask} of {vertices}");
    // Where the pixel mixes a finger with what is behind it, depth is the nearer surface's.
    assert!(depth_ok as f64 > 0.8 * on_mask as f64, "{depth_ok} of {on_mask}");

    // The contact sheet: both cameras side by side, one row per frame.
    let sheet = dir.path().join("sheet.png");
    let status = Command::new(env!("CARGO_BIN_EXE_synthgen")).arg("preview").arg(&out).arg("--out").arg(&sheet).args(["--frames", "3"]).status().unwrap();
    assert!(status.success());
    let (w, h) = image::image_dimensions(&sheet).unwrap();
    let labels: FrameLabels = ShardReader::open(&shard(&out, 0)).unwrap().next().unwrap().unwrap().labels().unwrap();
    assert_eq!((w, h), (2 * labels.cameras[0].width, 3 * labels.cameras[0].height));

    // Losing a shard and running the same command again redoes it, byte for byte.
    let before = std::fs::read(shard(&out, 1)).unwrap();
    std::fs::remove_file(shard(&out, 1)).unwrap();
    render(&out);
    assert!(std::fs::read(shard(&out, 1)).unwrap() == before, "the re-rendered shard differs");
}
