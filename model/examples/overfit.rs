//! Can the network memorise a handful of frames? Loads every sample of a dataset split into
//! memory, trains on random batches of it and reports, every `--eval-every` steps, the split's
//! MPVE in inference mode beside the mean mesh's on the same frames:
//!
//! `cargo run --release -p synthgen-model --example overfit -- DATASET --split train --steps 300 [--config model.toml] [--test test]`
//!
//! With `--test SPLIT`, each report also scores that split (held-out frames) against the
//! training split's mean mesh: whether what the network learnt generalises.
//!
//! Each report also gives the 3D loss in training mode (batch statistics), averaged over the
//! steps since the last report, beside the mean mesh's on the training frames (the same L1):
//! a network that beats the mean mesh there but not in inference mode has learnt what only
//! its batches' statistics tell it.
//!
//! With `--probe` (Spectral Graphormer only), each report also measures, in inference mode on
//! the training frames (the first 32), how much every stage's output differs between frames:
//! the across-frame standard deviation averaged over the output's elements, and its share of
//! the output's size (the rest is what every frame gets alike). A stage whose share collapses
//! passes nothing on that could tell the frames apart, and so nothing after it can.
//!
//! The configuration file is `synthgen model config`'s TOML (default: a small CPU network).

use std::path::PathBuf;

use burn::prelude::*;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use synthgen_model::data::{batch, Example, ShardList};
use synthgen_model::evaluate::evaluate;
use synthgen_model::label_models::LabelModels;
use synthgen_model::model::{HandNet, ModelConfig};
use synthgen_model::run_dir::TrainedRun;
use synthgen_model::template::TemplateSet;
use synthgen_model::train::{StepMetrics, TrainConfig, Trainer};

struct Args {
    data: PathBuf,
    split: Option<String>,
    test: Option<String>,
    steps: u64,
    eval_every: u64,
    config: Option<PathBuf>,
    seed: u64,
    probe: bool,
}

fn args() -> Args {
    let mut args = Args { data: PathBuf::new(), split: None, test: None, steps: 300, eval_every: 50, config: None, seed: 0, probe: false };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--split" => args.split = Some(value()),
            "--test" => args.test = Some(value()),
            "--steps" => args.steps = value().parse().expect("--steps N"),
            "--eval-every" => args.eval_every = value().parse().expect("--eval-every N"),
            "--config" => args.config = Some(value().into()),
            "--seed" => args.seed = value().parse().expect("--seed N"),
            "--probe" => args.probe = true,
            _ => args.data = a.into(),
        }
    }
    args
}

fn main() {
    let args = args();
    let config: TrainConfig = match &args.config {
        Some(path) => toml::from_str(&std::fs::read_to_string(path).expect("config file")).expect("a training configuration"),
        None => TrainConfig::cpu_small(),
    };
    let device = Device::default();
    let list = ShardList::open(&args.data, args.split.as_deref()).expect("dataset split");
    let load = |list: &ShardList| -> Vec<Example> { list.samples().map(|s| Example::from_sample(&s.unwrap(), config.image_size).unwrap()).collect() };
    let examples = load(&list);
    let held_out = args.test.as_deref().map(|split| load(&ShardList::open(&args.data, Some(split)).expect("test split")));
    let manifest = dataset_spec::DatasetManifest::read(&args.data).expect("dataset.json");
    let meshes = dataset_spec::Templates::read(&args.data, &manifest.templates).expect("templates");
    let meshes: [handmesh::TriMesh; 2] = std::array::from_fn(|h| handmesh::TriMesh::new(meshes.verts[h].clone(), meshes.faces[h].clone()));
    let templates = TemplateSet::compute([&meshes[0], &meshes[1]], config.model.template()).expect("templates");
    let labels = LabelModels::fit(&list, &config.model, 256).expect("label models");
    let batch_size = config.batch_size;
    // Both-hand L1 of the mean mesh on the training frames, what the 3D loss starts at.
    let mean = labels.mean_mesh.flat();
    let mean_l1 = examples.iter().flat_map(|e| e.vertices.iter().zip(&mean).map(|(v, m)| f64::from((v - m).abs()))).sum::<f64>()
        / (examples.len() * mean.len()) as f64;
    let mut trainer = Trainer::new(config, templates, labels, args.seed, &device).expect("model");
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    println!("{} samples, {} held out", examples.len(), held_out.as_ref().map_or(0, Vec::len));
    let started = std::time::Instant::now();
    let report = |trainer: &Trainer, m: &StepMetrics, train_l1: f64| {
        let run = trainer.to_run();
        let score = |examples: &[Example]| evaluate(&run, examples.chunks(8).map(<[Example]>::to_vec), None, &device, |_| {}).expect("evaluation");
        let r = score(&examples);
        let test = held_out.as_deref().map(|examples| {
            let t = score(examples);
            format!("  test MPVE {:.1} mm (PA {:.1}) mean mesh {:.1} mm", t.network.mpve_mm, t.network.pa_mpvpe_mm, t.mean_mesh.mpve_mm)
        });
        println!(
            "step {:4}: loss {:.4} (3D {:.4}, 2D {:.4}, edge {:.2e}, attention {:.3})  3D in training mode {:.4} vs the mean mesh's {:.4}  MPVE {:.1} mm (PA {:.1})  mean mesh {:.1} mm (PA {:.1}){}  {:.0} s",
            trainer.step,
            m.loss,
            m.vertices,
            m.reprojection,
            m.edge,
            m.attention,
            train_l1,
            mean_l1,
            r.network.mpve_mm,
            r.network.pa_mpvpe_mm,
            r.mean_mesh.mpve_mm,
            r.mean_mesh.pa_mpvpe_mm,
            test.unwrap_or_default(),
            started.elapsed().as_secs_f64()
        );
        if args.probe {
            probe(&run, &examples[..examples.len().min(32)], &mean, &device);
        }
    };
    report(
        &trainer,
        &StepMetrics {
            step: 0,
            loss: f32::NAN,
            vertices: f32::NAN,
            reprojection: f32::NAN,
            edge: f32::NAN,
            attention: f32::NAN,
            seconds: 0.0,
            learning_rate: 0.0,
        },
        f64::NAN,
    );
    let mut since_report = Vec::new();
    // Epochs of the examples in a new order each, as the training loader reads them.
    let mut order: Vec<usize> = Vec::new();
    while trainer.step < args.steps {
        if order.len() < batch_size {
            let mut epoch: Vec<usize> = (0..examples.len()).collect();
            epoch.shuffle(&mut rng);
            order.extend(epoch);
        }
        let picked: Vec<Example> = order.drain(..batch_size.min(examples.len())).map(|i| examples[i].clone()).collect();
        let metrics = trainer.step(&batch(&picked, &device));
        since_report.push(f64::from(metrics.vertices));
        if trainer.step % args.eval_every == 0 {
            report(&trainer, &metrics, since_report.iter().sum::<f64>() / since_report.len() as f64);
            since_report.clear();
        }
    }
}

/// Across-frame standard deviation of `x` (frames along its first axis), averaged over the
/// elements of a frame, and its share of the root mean square of the whole output.
fn spread<const D: usize>(x: Tensor<D>, frames: usize) -> (f64, f64) {
    let v: Vec<f32> = x.into_data().convert::<f32>().try_into_vec().expect("f32 data");
    let per_frame = v.len() / frames;
    let (mut across, mut alike) = (0f64, 0f64);
    for j in 0..per_frame {
        let column = (0..frames).map(|i| f64::from(v[i * per_frame + j]));
        let mean = column.clone().sum::<f64>() / frames as f64;
        across += column.map(|x| (x - mean).powi(2)).sum::<f64>() / frames as f64;
        alike += mean * mean;
    }
    let (across, alike) = ((across / per_frame as f64).sqrt(), (alike / per_frame as f64).sqrt());
    (across, across / across.hypot(alike).max(f64::MIN_POSITIVE))
}

/// Prints every stage's [`spread`] over `examples`, and the targets' offsets from the mean
/// mesh (what the last stage would have to reproduce).
fn probe(run: &TrainedRun, examples: &[Example], mean: &[f32], device: &Device) {
    let (HandNet::SpectralGraphormer(network), ModelConfig::SpectralGraphormer(config)) = (&run.model, &run.config.model) else {
        println!("  --probe measures the Spectral Graphormer's stages only");
        return;
    };
    let batch = batch(examples, device);
    let frames = examples.len();
    let stages = network.stages(batch.images);
    let [b, k, c] = stages.regions.dims();
    let features = config.fusion.channels;
    let mut rows = vec![
        (
            "backbone".to_string(),
            spread(stages.backbone.clone().reshape([frames, stages.backbone.dims().iter().product::<usize>() / frames]), frames),
        ),
        ("region features".to_string(), spread(stages.regions.clone().slice([0..b, 0..k, 0..features]), frames)),
    ];
    if c > features {
        rows.push(("region positions".to_string(), spread(stages.regions.slice([0..b, 0..k, features..c]), frames)));
    }
    rows.push(("masks".to_string(), spread(stages.masks, frames)));
    let offsets = network.decode(stages.blocks.last().expect("the encoder has blocks").clone());
    rows.extend(stages.blocks.into_iter().enumerate().map(|(i, t)| (format!("encoder block {i}"), spread(t, frames))));
    let v = mean.len() / 3;
    let targets = batch.vertices - Tensor::<3>::from_data(TensorData::new(mean.to_vec(), [1, v, 3]), device);
    rows.push(("offsets (m)".to_string(), spread(offsets, frames)));
    rows.push(("target offsets (m)".to_string(), spread(targets, frames)));
    for (stage, (across, share)) in rows {
        println!("    {stage:<20} across frames {across:9.3e}  share {share:.3}");
    }
}
