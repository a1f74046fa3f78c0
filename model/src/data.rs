//! Training data from a synthgen dataset: the shards of its index or of one split, each
//! sample turned into network inputs and targets ([`Example`]), stacked into a [`Batch`].
//!
//! Every camera's RGB image is resized to `size × size` and normalised with the ImageNet
//! statistics the backbones expect. The dataset's pixel coordinates have their origin at the
//! image corner (SPEC.md), so resizing scales the intrinsics exactly: `fx' = fx · size / W`,
//! `cx' = cx · size / W`. The reprojection loss is a pinhole projection, so fisheye rigs are
//! refused with a clear error.
//!
//! [`Loader`] streams batches of examples: for training, the shards in a new seeded order every
//! epoch and the samples through a shuffle buffer (so consecutive batches mix sequences, whose
//! frames are highly correlated), decoded by a pool of threads on a prefetch thread so that
//! decoding overlaps the training step.

use std::path::{Path, PathBuf};
use std::sync::mpsc;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use burn::prelude::*;
use dataset_spec::{listing_path, FrameLabels, HandPoints, Matrix4Rows, Sample, ShardIndex, ShardReader};
use image::imageops::FilterType;
use nalgebra::{Matrix3, Matrix4, Point3};
use serde::{Deserialize, Serialize};

use crate::augment::Augmentation;
use crate::loss::{Batch, Cameras};

/// ImageNet channel means and standard deviations (torchvision's), for RGB in [0, 1].
pub(crate) const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub(crate) const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Why a dataset cannot feed the network.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The index, a split listing, a shard or one of a sample's members does not read.
    #[error(transparent)]
    Dataset(#[from] dataset_spec::Error),
    /// A sample the network cannot use: its `head` is not a rigid pose, or a camera is not a
    /// pinhole.
    #[error("sample {key}: {reason}")]
    Sample {
        /// The sample's key.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An index or split listing (the path) with no shards.
    #[error("{} lists no shards", .0.display())]
    Empty(PathBuf),
    /// The pool of decoding threads cannot be started.
    #[error("cannot start the data loader's threads")]
    Threads(#[source] rayon::ThreadPoolBuildError),
}

/// The shards of a dataset, or of one of its splits, in index order.
#[derive(Clone, Debug, PartialEq)]
pub struct ShardList {
    /// The shard files, resolved against the listing's directory.
    pub shards: Vec<PathBuf>,
    /// Samples in all the shards, as the index records them.
    pub samples: u64,
}

impl ShardList {
    /// `split` names `splits/NAME.json`; `None` takes `shardindex.json` (all shards).
    pub fn open(root: &Path, split: Option<&str>) -> Result<Self, DataError> {
        let listing = listing_path(root, split);
        let index = ShardIndex::read(&listing)?;
        let dir = listing.parent().unwrap_or(root);
        let shards: Vec<PathBuf> = index.shardlist.iter().map(|e| e.path(dir)).collect();
        if shards.is_empty() {
            return Err(DataError::Empty(listing));
        }
        Ok(ShardList { shards, samples: index.shardlist.iter().map(|e| e.nsamples).sum() })
    }

    /// Every sample of every shard, in order.
    pub fn samples(&self) -> impl Iterator<Item = Result<Sample, DataError>> + '_ {
        self.shards.iter().flat_map(|path| match ShardReader::open(path) {
            Ok(reader) => Box::new(reader.map(|s| s.map_err(DataError::from))) as Box<dyn Iterator<Item = _>>,
            Err(e) => Box::new(std::iter::once(Err(e.into()))),
        })
    }
}

/// How a [`Loader`] reads a shard list.
#[derive(Clone, Debug, PartialEq)]
pub struct LoaderConfig {
    /// Examples per batch (0 is taken as 1); an epoch's last batch may be smaller.
    pub batch_size: usize,
    /// Side of the square network input per view (pixels).
    pub image_size: u32,
    /// Samples held for shuffling; 0 keeps the index order (evaluation).
    pub shuffle_buffer: usize,
    /// Seed of the shard order and the shuffle buffer (mixed with the epoch).
    pub seed: u64,
    /// Decoding threads.
    pub threads: usize,
    /// What changes the training images (nothing for evaluation).
    pub augment: Augmentation,
}

/// Batches of decoded examples from a shard list, one epoch at a time.
pub struct Loader {
    list: ShardList,
    config: LoaderConfig,
    pool: std::sync::Arc<rayon::ThreadPool>,
}

impl Loader {
    /// A loader over `list` with its own pool of `config.threads` decoding threads (at least
    /// one).
    pub fn new(list: ShardList, config: LoaderConfig) -> Result<Self, DataError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(config.threads.max(1))
            .thread_name(|i| format!("decode-{i}"))
            .build()
            .map_err(DataError::Threads)?;
        Ok(Self { list, config, pool: std::sync::Arc::new(pool) })
    }

    /// The batches of one epoch (the last may be smaller). With shuffling, every epoch has its
    /// own order, a function of the seed and `epoch` alone. Reading, shuffling and decoding run
    /// on a background thread, at most two batches ahead; dropping the iterator stops it.
    pub fn epoch(&self, epoch: u64) -> impl Iterator<Item = Result<Vec<Example>, DataError>> {
        let (sender, receiver) = mpsc::sync_channel(2);
        let mut shards = self.list.clone();
        let config = self.config.clone();
        let pool = self.pool.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        if config.shuffle_buffer > 0 {
            shards.shards.shuffle(&mut rng);
        }
        // The augmentation's own stream, one seed per sample in the epoch's order: images do
        // not depend on which thread decodes them, and the order not on the augmentation.
        let mut augment_seeds = rng.clone();
        augment_seeds.set_stream(1);
        std::thread::spawn(move || {
            let decode = |chunk: Vec<(Result<Sample, DataError>, u64)>| -> Result<Vec<Example>, DataError> {
                pool.install(|| {
                    chunk
                        .into_par_iter()
                        .map(|(s, seed)| {
                            let mut example = Example::from_sample(&s?, config.image_size)?;
                            config.augment.apply(&mut example, &mut ChaCha8Rng::seed_from_u64(seed));
                            Ok(example)
                        })
                        .collect()
                })
            };
            let batch_size = config.batch_size.max(1);
            let mut buffer: Vec<Result<Sample, DataError>> = Vec::with_capacity(config.shuffle_buffer + 1);
            let mut chunk = Vec::with_capacity(batch_size);
            let mut samples = shards.samples();
            loop {
                // Fill the buffer, then emit a random element of it; without a buffer, in order.
                let next = match samples.next() {
                    Some(s) if config.shuffle_buffer > 0 => {
                        buffer.push(s);
                        if buffer.len() <= config.shuffle_buffer {
                            continue;
                        }
                        Some(buffer.swap_remove(rng.random_range(0..buffer.len())))
                    }
                    Some(s) => Some(s),
                    None if buffer.is_empty() => None,
                    None => Some(buffer.swap_remove(rng.random_range(0..buffer.len()))),
                };
                let done = next.is_none();
                chunk.extend(next.map(|s| (s, augment_seeds.random::<u64>())));
                if chunk.len() == batch_size || (done && !chunk.is_empty()) {
                    if sender.send(decode(std::mem::take(&mut chunk))).is_err() {
                        return;
                    }
                }
                if done {
                    return;
                }
            }
        });
        receiver.into_iter()
    }
}

/// One sample as the network sees it, on the host. Every 3D quantity is in the **rig frame**
/// of its frame (the headset at that frame: `x_rig = head⁻¹ · x_world`), the frame the network
/// predicts in: the world frame moves with respect to the cameras, so part of a world-frame
/// target could not be seen in the images.
#[derive(Clone, Debug, PartialEq)]
pub struct Example {
    /// `[N, 3, size, size]`, normalised.
    pub images: Vec<f32>,
    /// `[V_left + V_right, 3]`, rig frame, metres.
    pub vertices: Vec<f32>,
    /// `[2 · 21, 3]`, the keypoints of both hands, rig frame, metres.
    pub joints: Vec<f32>,
    /// `[N, 3, 3]` row-major rig → camera rotations.
    pub rotation: Vec<f32>,
    /// `[N, 3]` (metres).
    pub translation: Vec<f32>,
    /// `[N, 4]`: fx, fy, cx, cy in pixels of the resized images.
    pub intrinsics: Vec<f32>,
    /// N, the sample's cameras, in the rig's camera order.
    pub views: usize,
    /// Side of every resized image (pixels).
    pub size: u32,
}

fn sample_error(sample: &Sample, reason: impl Into<String>) -> DataError {
    DataError::Sample { key: sample.key().to_string(), reason: reason.into() }
}

fn matrix(rows: &Matrix4Rows) -> Matrix4<f64> {
    Matrix4::from_fn(|i, j| rows[i][j])
}

/// `rig → world` of a sample's labels (its `head`), checked to be a rigid pose so that its
/// inverse is exact: `[Rᵀ, −Rᵀt]`.
fn head_pose(sample: &Sample, head: &Matrix4Rows) -> Result<(Matrix4<f64>, Matrix4<f64>), DataError> {
    let m = matrix(head);
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    let orthonormal = (r.transpose() * r - Matrix3::identity()).amax() < 1e-5 && (r.determinant() - 1.0).abs() < 1e-5;
    if !orthonormal || m.row(3) != Matrix4::<f64>::identity().row(3) {
        return Err(sample_error(sample, "`head` is not a rigid 4×4 pose (orthonormal rotation, last row 0 0 0 1)"));
    }
    let mut inverse = Matrix4::identity();
    inverse.fixed_view_mut::<3, 3>(0, 0).copy_from(&r.transpose());
    inverse.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-(r.transpose() * m.fixed_view::<3, 1>(0, 3))));
    Ok((m, inverse))
}

/// A sample's 3D labels in its rig frame.
#[derive(Clone, Debug, PartialEq)]
pub struct RigPoints {
    /// Mesh vertices of the left and the right hand (metres).
    pub vertices: HandPoints,
    /// The 21 keypoints of the left and the right hand (metres).
    pub joints: HandPoints,
}

fn points_in_rig(sample: &Sample, head: &Matrix4Rows) -> Result<RigPoints, DataError> {
    let (_, world_to_rig) = head_pose(sample, head)?;
    let to_rig = |points: HandPoints| -> HandPoints {
        points.map(|hand| {
            hand.iter()
                .map(|p| {
                    let q = world_to_rig.transform_point(&Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
                    [q.x as f32, q.y as f32, q.z as f32]
                })
                .collect()
        })
    };
    Ok(RigPoints { vertices: to_rig(sample.verts()?), joints: to_rig(sample.joints()?) })
}

impl Example {
    /// The network's view of `sample` at `size × size` pixels per camera, in its rig frame.
    pub fn from_sample(sample: &Sample, size: u32) -> Result<Self, DataError> {
        let labels: FrameLabels = sample.labels()?;
        let (rig_to_world, _) = head_pose(sample, &labels.head)?;
        let points = points_in_rig(sample, &labels.head)?;
        let flat = |p: &HandPoints| p.iter().flatten().flatten().copied().collect::<Vec<f32>>();
        let mut example = Example {
            images: Vec::with_capacity(labels.cameras.len() * 3 * (size * size) as usize),
            vertices: flat(&points.vertices),
            joints: flat(&points.joints),
            rotation: Vec::new(),
            translation: Vec::new(),
            intrinsics: Vec::new(),
            views: labels.cameras.len(),
            size,
        };
        for (c, camera) in rig_cameras(sample, &labels, &rig_to_world)?.cameras.iter().enumerate() {
            example.intrinsics.extend(camera.intrinsics.map(|v| v * size as f32));
            example.rotation.extend(camera.rotation.iter().flatten());
            example.translation.extend(camera.translation);
            example.images.extend(network_view(&sample.rgb(c as u8)?, size));
        }
        Ok(example)
    }
}

/// One camera of a sample as the network sees it, in the sample's rig frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigCamera {
    /// Rig → camera rotation, row-major.
    pub rotation: [[f32; 3]; 3],
    /// Rig → camera translation (metres).
    pub translation: [f32; 3],
    /// fx, fy, cx, cy as fractions of the image's width and height: the network resizes the
    /// whole image to a square, so these times its side are the intrinsics at any size.
    pub intrinsics: [f32; 4],
}

impl RigCamera {
    /// A pinhole camera from its labels: `k` in the dataset's pixel convention (SPEC.md) for
    /// a `width × height` image, and its rig → camera pose.
    pub fn from_labels(k: &[[f64; 3]; 3], width: u32, height: u32, cam_from_rig: &Matrix4<f64>) -> Self {
        let (w, h) = (f64::from(width), f64::from(height));
        RigCamera {
            rotation: std::array::from_fn(|r| std::array::from_fn(|j| cam_from_rig[(r, j)] as f32)),
            translation: std::array::from_fn(|r| cam_from_rig[(r, 3)] as f32),
            intrinsics: [k[0][0] / w, k[1][1] / h, k[0][2] / w, k[1][2] / h].map(|v| v as f32),
        }
    }
}

/// A sample's cameras in its rig frame, in the rig's camera order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigCameras {
    /// One per view.
    pub cameras: Vec<RigCamera>,
}

impl RigCameras {
    /// The largest difference of any rotation entry, translation (metres) or normalised
    /// intrinsic between two rigs of the same camera count; `None` for different counts.
    pub fn max_difference(&self, other: &RigCameras) -> Option<f32> {
        let flat = |r: &RigCameras| -> Vec<f32> {
            r.cameras
                .iter()
                .flat_map(|c| c.rotation.iter().flatten().chain(&c.translation).chain(&c.intrinsics).copied().collect::<Vec<_>>())
                .collect()
        };
        (self.cameras.len() == other.cameras.len()).then(|| flat(self).iter().zip(flat(other)).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max))
    }
}

/// The cameras of `sample` in its rig frame (`x_cam = T_cam_world · head · x_rig`), refusing
/// any that is not a pinhole: the reprojection loss and the triangulation project pinholes
/// only.
pub(crate) fn rig_cameras(sample: &Sample, labels: &FrameLabels, rig_to_world: &Matrix4<f64>) -> Result<RigCameras, DataError> {
    let cameras = labels.cameras.iter().enumerate().map(|(c, camera)| {
        if camera.distortion != "pinhole" {
            return Err(sample_error(sample, format!("camera {c} is {}: the reprojection loss projects pinhole cameras only", camera.distortion)));
        }
        Ok(RigCamera::from_labels(&camera.k, camera.width, camera.height, &(matrix(&camera.t_cam_world) * rig_to_world)))
    });
    Ok(RigCameras { cameras: cameras.collect::<Result<_, _>>()? })
}

/// A sample's 3D labels and cameras in its rig frame, without decoding any image.
pub fn rig_labels(sample: &Sample) -> Result<(RigPoints, RigCameras), DataError> {
    let labels: FrameLabels = sample.labels()?;
    let (rig_to_world, _) = head_pose(sample, &labels.head)?;
    Ok((points_in_rig(sample, &labels.head)?, rig_cameras(sample, &labels, &rig_to_world)?))
}

/// An RGB image as the network's `[3, size, size]` input: resized (the whole image, so the
/// aspect ratio changes as the intrinsics do) and ImageNet-normalised.
pub fn network_view(rgb: &image::RgbImage, size: u32) -> Vec<f32> {
    let resized = image::imageops::resize(rgb, size, size, FilterType::Triangle);
    (0..3).flat_map(|channel| resized.pixels().map(move |p| (f32::from(p.0[channel]) / 255.0 - MEAN[channel]) / STD[channel])).collect()
}

/// Stacks examples of the same shape into a batch on `device`.
///
/// # Panics
/// When the examples differ in views, size or vertex count (one dataset gives one shape).
pub fn batch(examples: &[Example], device: &Device) -> Batch {
    let first = &examples[0];
    let (b, n, s) = (examples.len(), first.views, first.size as usize);
    let v = first.vertices.len() / 3;
    assert!(examples.iter().all(|e| (e.views, e.size, e.vertices.len()) == (n, first.size, v * 3)), "examples of different shapes");
    let stack = |part: fn(&Example) -> &[f32]| examples.iter().flat_map(|e| part(e).iter().copied()).collect::<Vec<f32>>();
    Batch {
        images: tensor(stack(|e| &e.images), [b, n, 3, s, s], device),
        vertices: tensor(stack(|e| &e.vertices), [b, v, 3], device),
        cameras: Cameras {
            rotation: tensor(stack(|e| &e.rotation), [b, n, 3, 3], device),
            translation: tensor(stack(|e| &e.translation), [b, n, 3], device),
            intrinsics: tensor(stack(|e| &e.intrinsics), [b, n, 4], device),
        },
    }
}

fn tensor<const D: usize>(data: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data, shape), device)
}
