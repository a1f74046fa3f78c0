//! Is where the hands are readable from the pixels without learning features? Scores, on a
//! dataset's `test` split, predictors fitted on its `train` split that see the images only as
//! raw pixel vectors (both views resized to `--size` px, network-normalised), beside the mean
//! mesh and an oracle that knows each hand's true centroid:
//!
//! `cargo run -p synthgen-model --example pixel_baselines -- DATASET [--size 16]`
//!
//! - nearest neighbours in pixel space (the mean of the k nearest training frames' meshes);
//! - ridge regression from pixels to the mesh (solved in its dual form, an n × n system);
//! - the mean mesh moved, hand by hand, to the true centroid (what knowing only where each
//!   hand is would score).
//!
//! Where these barely beat the mean mesh, the network has to learn to find the hands before
//! anything else can improve: nothing about them is linear in the pixels.

use nalgebra::DMatrix;
use synthgen_model::data::{Example, ShardList};
use synthgen_model::metrics::MetricSums;
use synthgen_model::model::Hands;

fn main() {
    let mut args = std::env::args().skip(1);
    let data = std::path::PathBuf::from(args.next().expect("DATASET"));
    let size: u32 = match (args.next().as_deref(), args.next()) {
        (Some("--size"), Some(n)) => n.parse().expect("--size N"),
        _ => 16,
    };
    let load = |split: &str| -> Vec<Example> {
        let list = ShardList::open(&data, Some(split)).expect("dataset split");
        list.samples().map(|s| Example::from_sample(&s.expect("sample"), size).expect("example")).collect()
    };
    let (train, test) = (load("train"), load("test"));
    let values = train[0].vertices.len();
    // Both hands have the same vertex count in the datasets this reads.
    let split = values / 6;
    let mean: Vec<f64> = (0..values).map(|i| train.iter().map(|e| f64::from(e.vertices[i])).sum::<f64>() / train.len() as f64).collect();
    let score = |name: &str, predict: &dyn Fn(usize) -> Vec<f64>| {
        let mut sums = MetricSums::new(Hands::Both);
        for (j, e) in test.iter().enumerate() {
            let points = |v: &[f32]| v.chunks(3).map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>();
            let predicted: Vec<f32> = predict(j).into_iter().map(|x| x as f32).collect();
            sums.add_vertices(&points(&predicted), &points(&e.vertices), split);
        }
        let m = sums.metrics();
        println!("{name:<48} test MPVE {:6.1} mm (PA {:.1})", m.mpve_mm, m.pa_mpvpe_mm);
    };
    println!("{} training and {} test frames, {size} px per view", train.len(), test.len());
    score("mean mesh", &|_| mean.clone());
    let centroid = |v: &[f64], hand: usize| -> [f64; 3] {
        let part = &v[hand * split * 3..(hand + 1) * split * 3];
        [0, 1, 2].map(|c| part.iter().skip(c).step_by(3).sum::<f64>() / split as f64)
    };
    score("oracle: mean mesh at the true hand centroids", &|j| {
        let truth: Vec<f64> = test[j].vertices.iter().map(|&x| f64::from(x)).collect();
        let mut moved = mean.clone();
        for hand in 0..2 {
            let (to, from) = (centroid(&truth, hand), centroid(&mean, hand));
            for (i, x) in moved[hand * split * 3..(hand + 1) * split * 3].iter_mut().enumerate() {
                *x += to[i % 3] - from[i % 3];
            }
        }
        moved
    });
    let pixels = |e: &Example| e.images.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
    let (x_train, x_test): (Vec<_>, Vec<_>) = (train.iter().map(pixels).collect(), test.iter().map(pixels).collect());
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    for k in [1, 5, 20] {
        score(&format!("{k} nearest neighbours in pixel space"), &|j| {
            let mut by_distance: Vec<(f64, usize)> =
                x_train.iter().enumerate().map(|(i, x)| (x.iter().zip(&x_test[j]).map(|(a, b)| (a - b).powi(2)).sum(), i)).collect();
            by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut mesh = vec![0.0; values];
            for &(_, i) in &by_distance[..k] {
                mesh.iter_mut().zip(&train[i].vertices).for_each(|(m, &v)| *m += f64::from(v) / k as f64);
            }
            mesh
        });
    }
    let n = train.len();
    let gram = DMatrix::from_fn(n, n, |i, j| dot(&x_train[i], &x_train[j]));
    let offsets = DMatrix::from_fn(n, values, |i, c| f64::from(train[i].vertices[c]) - mean[c]);
    let scale = gram.trace() / n as f64;
    for lambda in [0.1, 1.0, 10.0] {
        let alpha = (&gram + DMatrix::identity(n, n) * (lambda * scale)).lu().solve(&offsets).expect("a regularised Gram matrix is invertible");
        score(&format!("ridge regression on pixels, λ = {lambda} · mean |x|²"), &|j| {
            let k = DMatrix::from_fn(1, n, |_, i| dot(&x_test[j], &x_train[i]));
            let offset = k * &alpha;
            (0..values).map(|c| mean[c] + offset[(0, c)]).collect()
        });
    }
}
