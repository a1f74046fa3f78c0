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
//! The configuration file is `synthgen model config`'s TOML (default: a small CPU network).

use std::path::PathBuf;

use burn::prelude::*;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use synthgen_model::data::{batch, Example, ShardList};
use synthgen_model::label_models::LabelModels;
use synthgen_model::template::TemplateSet;
use synthgen_model::train::{evaluate, StepMetrics, TrainConfig, Trainer};

struct Args {
    data: PathBuf,
    split: Option<String>,
    test: Option<String>,
    steps: u64,
    eval_every: u64,
    config: Option<PathBuf>,
    seed: u64,
}

fn args() -> Args {
    let mut args = Args { data: PathBuf::new(), split: None, test: None, steps: 300, eval_every: 50, config: None, seed: 0 };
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
            "step {:4}: loss {:.4} (3D {:.4}, 2D {:.4}, edge {:.2e})  3D in training mode {:.4} vs the mean mesh's {:.4}  MPVE {:.1} mm (PA {:.1})  mean mesh {:.1} mm (PA {:.1}){}  {:.0} s",
            trainer.step,
            m.loss,
            m.vertices,
            m.reprojection,
            m.edge,
            train_l1,
            mean_l1,
            r.network.mpve_mm,
            r.network.pa_mpvpe_mm,
            r.mean_mesh.mpve_mm,
            r.mean_mesh.pa_mpvpe_mm,
            test.unwrap_or_default(),
            started.elapsed().as_secs_f64()
        );
    };
    report(
        &trainer,
        &StepMetrics { step: 0, loss: f32::NAN, vertices: f32::NAN, reprojection: f32::NAN, edge: f32::NAN, seconds: 0.0, learning_rate: 0.0 },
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
