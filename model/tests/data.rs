//! Batches from a dataset written by `dataset_spec`: shapes, normalisation, and cameras
//! rescaled with the images so that a vertex projects where it is in the resized image.

use burn::prelude::*;
use dataset_spec::{
    build_index, CameraLabels, Counts, FrameLabels, Matrix4Rows, Member, RgbFormat, Sample, SampleKey, ShardWriter, DEFAULT_VERTS_PER_HAND,
};
use nalgebra::{Matrix4, Point3, Rotation3, Vector3};
use synthgen_model::augment::Augmentation;
use synthgen_model::baselines::ParametricConfig;
use synthgen_model::data::{batch, Example, Loader, LoaderConfig, ShardList};
use synthgen_model::label_models::LabelModels;
use synthgen_model::model::ModelConfig;

const W: u32 = 64;
const H: u32 = 48;

/// A sample whose cameras look down +z from x = ±3 cm of the headset, with a marked vertex 40 cm
/// ahead of it; the image is mid-grey. `head` is the headset's `world ← head` pose: the world
/// vertices and `T_cam_world` are written through it, as the generator does.
fn sample(sequence: u32, frame: u32, distortion: &str) -> Sample {
    sample_with_head(sequence, frame, distortion, Matrix4::identity())
}

fn sample_with_head(sequence: u32, frame: u32, distortion: &str, head: Matrix4<f64>) -> Sample {
    let mut s = Sample::new(SampleKey::new(sequence, frame).unwrap());
    let mut rig = [vec![[0.0f32, 0.0, 0.4]; DEFAULT_VERTS_PER_HAND], vec![[0.0f32, 0.0, 0.4]; DEFAULT_VERTS_PER_HAND]];
    rig[1][7] = [0.05, -0.02, 0.4];
    rig[0][0] = [sequence as f32, frame as f32, 0.4]; // names the sample in a batch
    rig[1][0] = [0.1 * sequence as f32, 0.01 * frame as f32, 0.4];
    let world = rig.map(|hand| {
        hand.iter()
            .map(|p| {
                let q = head.transform_point(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect::<Vec<_>>()
    });
    s.set_verts(&world).unwrap();
    s.set_joints(&[vec![[0.0; 3]; 21], vec![[0.0; 3]; 21]]).unwrap();
    let rows = |m: Matrix4<f64>| -> Matrix4Rows { std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])) };
    let camera = |x: f64| {
        let cam_rig = Matrix4::new_translation(&Vector3::new(-x, 0.0, 0.0));
        CameraLabels {
            distortion: distortion.to_owned(),
            width: W,
            height: H,
            k: [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]],
            t_cam_world: rows(cam_rig * head.try_inverse().unwrap()),
            ..CameraLabels::default()
        }
    };
    let labels = FrameLabels { sequence, frame, head: rows(head), cameras: vec![camera(0.03), camera(-0.03)], ..FrameLabels::default() };
    s.set_labels(&labels).unwrap();
    for c in 0..2 {
        s.set_rgb(c, RgbFormat::Png, &image::RgbImage::from_pixel(W, H, image::Rgb([128, 128, 128]))).unwrap();
        s.set_depth(c, &dataset_spec::DepthMap { width: W, height: H, metres: vec![0.0; (W * H) as usize] }).unwrap();
        s.set_mask(c, &image::GrayImage::new(W, H)).unwrap();
    }
    s
}

fn dataset(distortion: &str) -> tempfile::TempDir {
    dataset_of(distortion, 2, 2)
}

fn dataset_of(distortion: &str, sequences: u32, frames: u32) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let members = Member::full_set(2, RgbFormat::Png);
    for sequence in 0..sequences {
        let mut writer = ShardWriter::create(dir.path(), sequence, &members).unwrap();
        for frame in 0..frames {
            writer.write_sample(&sample(sequence, frame, distortion)).unwrap();
        }
        writer.finish().unwrap();
    }
    let report = build_index(dir.path(), &Counts::new(u64::from(sequences * frames), frames).unwrap()).unwrap();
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
    assert_eq!(batch.vertices.dims(), [3, 2 * DEFAULT_VERTS_PER_HAND, 3]);
    // Mid-grey (128/255) normalised per channel.
    let pixel: Vec<f32> = batch.images.clone().slice([0..1, 0..1, 0..3, 5..6, 5..6]).into_data().try_into_vec::<f32>().unwrap();
    for (c, (mean, std)) in [(0.485f32, 0.229f32), (0.456, 0.224), (0.406, 0.225)].iter().enumerate() {
        assert!((pixel[c] - (128.0 / 255.0 - mean) / std).abs() < 1e-5, "channel {c}: {}", pixel[c]);
    }
    // The marked vertex: at (50·(0.05−0.03)/0.4 + 32, 50·(−0.02)/0.4 + 24) = (34.5, 21.5) in the
    // 64×48 image of camera 0, so (17.25, 14.333…) in the 32×32 one.
    let projected: Vec<f32> = batch
        .cameras
        .project(batch.vertices.clone())
        .slice([0..1, 0..1, DEFAULT_VERTS_PER_HAND + 7..DEFAULT_VERTS_PER_HAND + 8, 0..2])
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert!((projected[0] - 17.25).abs() < 1e-4 && (projected[1] - 21.5 * 32.0 / 48.0).abs() < 1e-4, "{projected:?}");
}

#[test]
fn examples_are_in_the_rig_frame_of_their_frame() {
    // The headset turned 20° about y and 15° about x and moved: the world vertices and cameras
    // move with it, the rig-frame example does not.
    let rotation = Rotation3::from_euler_angles(0.26, 0.35, 0.0).to_homogeneous();
    let head = Matrix4::new_translation(&Vector3::new(0.01, -0.02, 0.015)) * rotation;
    let moved = Example::from_sample(&sample_with_head(0, 0, "pinhole", head), 32).unwrap();
    let still = Example::from_sample(&sample(0, 0, "pinhole"), 32).unwrap();
    let marked = 3 * (DEFAULT_VERTS_PER_HAND + 7);
    let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
    assert!(close(&moved.vertices[marked..marked + 3], &[0.05, -0.02, 0.4]), "{:?}", &moved.vertices[marked..marked + 3]);
    assert!(close(&moved.vertices, &still.vertices));
    assert!(close(&moved.rotation, &still.rotation) && close(&moved.translation, &still.translation));
    // A head that is not a pose is refused by name.
    let skewed = sample_with_head(0, 0, "pinhole", Matrix4::new_nonuniform_scaling(&Vector3::new(1.0, 2.0, 1.0)));
    let error = Example::from_sample(&skewed, 32).unwrap_err().to_string();
    assert!(error.contains("s000000f0000") && error.contains("`head`"), "{error}");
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

/// `(sequence, frame)` of every example of every batch of an epoch.
fn epoch_order(loader: &Loader, epoch: u64) -> Vec<Vec<(u32, u32)>> {
    loader.epoch(epoch).map(|b| b.unwrap().iter().map(|e| (e.vertices[0] as u32, e.vertices[1] as u32)).collect()).collect()
}

#[test]
fn the_loader_shuffles_across_sequences_reproducibly_and_visits_every_sample_once() {
    let dir = dataset_of("pinhole", 6, 5);
    let list = ShardList::open(dir.path(), None).unwrap();
    let config = LoaderConfig { batch_size: 4, image_size: 32, shuffle_buffer: 12, seed: 7, threads: 2, augment: Augmentation::default() };
    let loader = Loader::new(list.clone(), config.clone()).unwrap();
    let first = epoch_order(&loader, 0);
    assert_eq!(first.iter().map(Vec::len).collect::<Vec<_>>(), [4, 4, 4, 4, 4, 4, 4, 2]);
    let mut all: Vec<(u32, u32)> = first.concat();
    all.sort();
    assert_eq!(all, (0..6).flat_map(|s| (0..5).map(move |f| (s, f))).collect::<Vec<_>>(), "every sample exactly once");
    // Shuffled across sequences: batches mix sequences, and frames leave their order.
    let mixed = first.iter().filter(|b| b.iter().any(|e| e.0 != b[0].0)).count();
    assert!(mixed >= 6, "only {mixed} of 8 batches mix sequences: {first:?}");
    assert_eq!(epoch_order(&loader, 0), first, "same seed and epoch, same order");
    assert_ne!(epoch_order(&loader, 1), first, "each epoch has its own order");
    let other = Loader::new(list.clone(), LoaderConfig { seed: 8, ..config.clone() }).unwrap();
    assert_ne!(epoch_order(&other, 0), first, "the seed changes the order");
    // Without a buffer: index order.
    let ordered = Loader::new(list, LoaderConfig { shuffle_buffer: 0, ..config }).unwrap();
    assert_eq!(epoch_order(&ordered, 3).concat(), (0..6).flat_map(|s| (0..5).map(move |f| (s, f))).collect::<Vec<_>>());
}

/// Every image of an epoch, keyed by `(sequence, frame)`.
fn epoch_images(loader: &Loader, epoch: u64) -> Vec<((u32, u32), Vec<f32>)> {
    let mut images: Vec<_> = loader.epoch(epoch).flat_map(|b| b.unwrap()).map(|e| ((e.vertices[0] as u32, e.vertices[1] as u32), e.images)).collect();
    images.sort_by_key(|(key, _)| *key);
    images
}

#[test]
fn augmentation_changes_only_the_images_anew_each_epoch_and_reproducibly() {
    let dir = dataset_of("pinhole", 3, 4);
    let list = ShardList::open(dir.path(), None).unwrap();
    let plain = LoaderConfig { batch_size: 4, image_size: 32, shuffle_buffer: 6, seed: 7, threads: 2, augment: Augmentation::default() };
    let augmented = LoaderConfig { augment: Augmentation::photometric(), ..plain.clone() };
    let loader = Loader::new(list.clone(), augmented.clone()).unwrap();
    let plain_loader = Loader::new(list.clone(), plain).unwrap();
    assert_eq!(epoch_order(&loader, 2), epoch_order(&plain_loader, 2), "the augmentation leaves the order alone");
    let (original, first) = (epoch_images(&plain_loader, 0), epoch_images(&loader, 0));
    assert!(original.iter().zip(&first).all(|(a, b)| a.0 == b.0 && a.1 != b.1), "every image changes");
    assert_eq!(epoch_images(&loader, 0), first, "same seed and epoch, same images");
    let one_thread = Loader::new(list, LoaderConfig { threads: 1, ..augmented }).unwrap();
    assert_eq!(epoch_images(&one_thread, 0), first, "the images do not depend on the decoding threads");
    assert!(epoch_images(&loader, 1).iter().zip(&first).all(|(a, b)| a.1 != b.1), "each epoch draws anew");
}

#[test]
fn the_parametric_pca_is_of_the_right_hand_on_every_fourth_sample() {
    // Three sequences of four frames: samples 0, 4 and 8 are the first frames of the three
    // sequences (a quarter spread over them), where the first quarter would be sequence 0 alone.
    let dir = dataset_of("pinhole", 3, 4);
    let list = ShardList::open(dir.path(), None).unwrap();
    let model = ModelConfig::Parametric(ParametricConfig { components: 1, ..ParametricConfig::default() });
    let pca = LabelModels::fit(&list, &model, 4).unwrap().pca.expect("a parametric run fits a PCA");
    assert_eq!(pca.mean.len(), 3 * DEFAULT_VERTS_PER_HAND, "the right hand alone");
    assert!((pca.mean[0] - 0.1).abs() < 1e-6 && pca.mean[1].abs() < 1e-6, "{:?}", &pca.mean[..3]);
    // Its one component is the spread of that vertex over the sequences: x at 0, 0.1, 0.2 m.
    let spread = (pca.components[0].powi(2) + pca.components[1].powi(2)).sqrt();
    assert!((spread - 0.1).abs() < 1e-5, "standard deviation {spread}");
    // Too few samples for the components asked for is an error naming both.
    let many = ModelConfig::Parametric(ParametricConfig { components: 3, ..ParametricConfig::default() });
    let error = LabelModels::fit(&list, &many, 4).unwrap_err().to_string();
    assert!(error.contains("PCA of 3 meshes") && error.contains("3 components"), "{error}");
}
