//! Batches from a dataset written by `dataset_spec`: shapes, normalisation, and cameras
//! rescaled with the images so that a vertex projects where it is in the resized image.

use burn::prelude::*;
use dataset_spec::{build_index, Counts, Member, RgbFormat, Sample, SampleKey, ShardWriter, VERTS_PER_HAND};
use synthgen_model::data::{batch, Example, ShardList};

const W: u32 = 64;
const H: u32 = 48;

/// A sample whose cameras look down +z from x = ±3 cm, with a marked vertex 40 cm ahead; the
/// image is mid-grey with the vertex's pixel white.
fn sample(sequence: u32, frame: u32, distortion: &str) -> Sample {
    let mut s = Sample::new(SampleKey::new(sequence, frame).unwrap());
    let mut verts = [vec![[0.0f32, 0.0, 0.4]; VERTS_PER_HAND], vec![[0.0f32, 0.0, 0.4]; VERTS_PER_HAND]];
    verts[1][7] = [0.05, -0.02, 0.4];
    s.set_verts(&verts).unwrap();
    s.set_joints(&[vec![[0.0; 3]; 21], vec![[0.0; 3]; 21]]).unwrap();
    let camera = |x: f64| {
        serde_json::json!({
            "distortion": distortion,
            "width": W, "height": H,
            "K": [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]],
            "T_cam_world": [[1.0, 0.0, 0.0, -x], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
        })
    };
    s.set_labels(&serde_json::json!({ "sequence": sequence, "frame": frame, "cameras": [camera(0.03), camera(-0.03)] })).unwrap();
    for c in 0..2 {
        s.set_rgb(c, RgbFormat::Png, &image::RgbImage::from_pixel(W, H, image::Rgb([128, 128, 128]))).unwrap();
        s.set_depth(c, &dataset_spec::DepthMap { width: W, height: H, metres: vec![0.0; (W * H) as usize] }).unwrap();
        s.set_mask(c, &image::GrayImage::new(W, H)).unwrap();
    }
    s
}

fn dataset(distortion: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let members = Member::full_set(2, RgbFormat::Png);
    for sequence in 0..2 {
        let mut writer = ShardWriter::create(dir.path(), sequence, &members).unwrap();
        for frame in 0..2 {
            writer.write_sample(&sample(sequence, frame, distortion)).unwrap();
        }
        writer.finish().unwrap();
    }
    let report = build_index(dir.path(), &Counts::new(4, 2).unwrap()).unwrap();
    report.index.write(&dir.path().join(dataset_spec::INDEX_FILE)).unwrap();
    dir
}

#[test]
fn a_batch_holds_resized_normalised_views_and_rescaled_cameras() {
    let dir = dataset("pinhole");
    let list = ShardList::open(dir.path(), None).unwrap();
    assert_eq!(list.shards.len(), 2);
    let examples: Vec<Example> = list.samples().map(|s| Example::from_sample(&s.unwrap(), 32).unwrap()).collect();
    assert_eq!(examples.len(), 4);
    let device = Device::default();
    let batch = batch(&examples[..3], &device);
    assert_eq!(batch.images.dims(), [3, 2, 3, 32, 32]);
    assert_eq!(batch.vertices.dims(), [3, 2 * VERTS_PER_HAND, 3]);
    // Mid-grey (128/255) normalised per channel.
    let pixel: Vec<f32> = batch.images.clone().slice([0..1, 0..1, 0..3, 5..6, 5..6]).into_data().try_into_vec::<f32>().unwrap();
    for (c, (mean, std)) in [(0.485f32, 0.229f32), (0.456, 0.224), (0.406, 0.225)].iter().enumerate() {
        assert!((pixel[c] - (128.0 / 255.0 - mean) / std).abs() < 1e-5, "channel {c}: {}", pixel[c]);
    }
    // The marked vertex: at (50·(0.05−0.03)/0.4 + 32, 50·(−0.02)/0.4 + 24) = (34.5, 21.5) in the
    // 64×48 image of camera 0, so (17.25, 14.333…) in the 32×32 one.
    let projected: Vec<f32> = batch.cameras.project(batch.vertices.clone()).slice([0..1, 0..1, VERTS_PER_HAND + 7..VERTS_PER_HAND + 8, 0..2]).into_data().try_into_vec::<f32>().unwrap();
    assert!((projected[0] - 17.25).abs() < 1e-4 && (projected[1] - 21.5 * 32.0 / 48.0).abs() < 1e-4, "{projected:?}");
}

#[test]
fn fisheye_cameras_and_missing_splits_are_refused_by_name() {
    let dir = dataset("fisheye_equidistant");
    let list = ShardList::open(dir.path(), None).unwrap();
    let sample = list.samples().next().unwrap().unwrap();
    let error = Example::from_sample(&sample, 32).unwrap_err().to_string();
    assert!(error.contains("s000000f0000") && error.contains("pinhole"), "{error}");
    let error = ShardList::open(dir.path(), Some("test")).unwrap_err().to_string();
    assert!(error.contains("test.json"), "{error}");
}
