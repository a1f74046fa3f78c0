//! Benchmarks of the Blender bridge on the default hand assets (real Cycles renders):
//!
//! 1. persistent worker vs. one Blender process per frame, same frames: throughput ratio;
//! 2. orchestration overhead: pool wall time over the sum of the workers' render times;
//! 3. worker resident memory at frame 100 and at the last frame of one long-lived worker.
//!
//! ```text
//! cargo bench -p synthgen --bench render_worker -- [--frames 50] [--overhead-frames 200]
//!     [--memory-frames 2000] [--size 64x48] [--samples 16] [--out DIR]
//! ```

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::Isometry3;
use synthgen::assets::{HandAsset, HandSide};
use synthgen::render::camera::blender_camera;
use synthgen::render::{
    CameraFrame, CameraSetup, FrameRequest, MeshSetup, OutputPaths, PoolConfig, PoolEvent, Provisioner, RenderPool, RenderSettings, SceneSetup,
    SensorParams, SkinParams, Worker, WorldParams, DEFAULT_REPLY_TIMEOUT,
};
use synthgen::rig::{Camera, CameraSpec, IntrinsicsSpec, PoseSpec};

struct Options {
    frames: u64,
    overhead_frames: u64,
    memory_frames: u64,
    size: [u32; 2],
    samples: u32,
    /// Keep the rendered files here (default: a temporary folder).
    out: Option<std::path::PathBuf>,
}

fn options() -> Result<Options> {
    let mut o = Options { frames: 50, overhead_frames: 200, memory_frames: 2000, size: [64, 48], samples: 16, out: None };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        if flag == "--bench" {
            continue; // added by `cargo bench`
        }
        let value = args.next().with_context(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--frames" => o.frames = value.parse()?,
            "--overhead-frames" => o.overhead_frames = value.parse()?,
            "--memory-frames" => o.memory_frames = value.parse()?,
            "--samples" => o.samples = value.parse()?,
            "--out" => o.out = Some(value.into()),
            "--size" => {
                let (w, h) = value.split_once('x').context("--size is WIDTHxHEIGHT")?;
                o.size = [w.parse()?, h.parse()?];
            }
            other => bail!("unknown option {other}"),
        }
    }
    Ok(o)
}

/// A pinhole camera (≈ 53° horizontal field of view) in front of both hands' rest poses,
/// looking down the assets' −z axis with the whole pair in view.
fn camera_for(hands: &[HandAsset; 2], size: [u32; 2]) -> Result<Camera> {
    let points = hands.iter().flat_map(|h| h.mesh.positions.iter());
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for p in points {
        for i in 0..3 {
            lo[i] = lo[i].min(f64::from(p[i]));
            hi[i] = hi[i].max(f64::from(p[i]));
        }
    }
    let centre: [f64; 3] = std::array::from_fn(|i| 0.5 * (lo[i] + hi[i]));
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let (w, h) = (f64::from(size[0]), f64::from(size[1]));
    let distance = extent / 0.9 + (hi[2] - lo[2]) * 0.5;
    Ok(CameraSpec {
        name: "bench".into(),
        model: "pinhole".into(),
        intrinsics: IntrinsicsSpec { fx: w, fy: w, cx: 0.5 * (w - 1.0), cy: 0.5 * (h - 1.0), width: size[0], height: size[1], fov_max_deg: None },
        // Columns: camera x = asset +x, camera y (down) = asset −y, camera z = asset −z.
        rig_from_camera: PoseSpec {
            rotation: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            translation: [centre[0], centre[1], centre[2] + distance],
        },
    }
    .validate(0)?)
}

/// Frame `i`: the hands moved by a few millimetres so that every frame re-syncs geometry,
/// as real frames do.
fn frame(i: u64, hands: &[HandAsset; 2], camera: &Camera, hdri: &Path, dir: &Path) -> Result<FrameRequest> {
    let t = i as f32 * 0.37;
    let offset = [0.004 * t.sin(), 0.004 * t.cos(), 0.0];
    let world_from_camera: Isometry3<f64> = *camera.rig_from_camera();
    Ok(FrameRequest {
        frame_id: i,
        positions: hands.iter().map(|h| h.mesh.positions.iter().map(|p| [p[0] + offset[0], p[1] + offset[1], p[2]]).collect()).collect(),
        velocities: vec![],
        skins: vec![SkinParams::default(), SkinParams::default()],
        world: WorldParams::neutral(hdri.to_path_buf()),
        sensor: SensorParams::IDEAL,
        cameras: vec![CameraFrame {
            blender: blender_camera(camera, &world_from_camera)?,
            seed: i as u32,
            noise_seed: i as u32,
            outputs: OutputPaths {
                rgb: dir.join(format!("{i}.png")),
                depth: dir.join(format!("{i}_depth.exr")),
                mask: dir.join(format!("{i}_mask.png")),
            },
        }],
    })
}

fn main() -> Result<()> {
    let o = options()?;
    let provisioner = Provisioner::new(None)?;
    let blender = provisioner.provide(&mut |line| eprintln!("{line}"))?;
    let script = provisioner.worker_script()?;
    let info = blender.probe()?;
    let hdri = info.studio_hdris()?.into_iter().find(|p| p.ends_with("forest.exr")).context("forest.exr")?;
    let hands = [HandAsset::default_hand(HandSide::Left)?, HandAsset::default_hand(HandSide::Right)?];
    let camera = camera_for(&hands, o.size)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let render = RenderSettings { samples: o.samples, ..RenderSettings::default() };
    let setup = SceneSetup {
        render: RenderSettings { threads: threads as u32, ..render.clone() },
        meshes: hands.iter().map(MeshSetup::from_hand).collect(),
        cameras: vec![CameraSetup::for_camera(&camera)],
    };
    let dir = tempfile::tempdir()?;
    let out = o.out.as_deref().unwrap_or(dir.path());
    println!(
        "Blender {}; {}×{} px, {} samples, adaptive {:?}, denoise {}, {} threads; hands {} + {} vertices",
        info.version,
        o.size[0],
        o.size[1],
        o.samples,
        render.adaptive_threshold,
        render.denoise,
        threads,
        hands[0].mesh.positions.len(),
        hands[1].mesh.positions.len()
    );
    let pool_config = |frames_per_worker| PoolConfig {
        workers: 1,
        total_threads: threads,
        frames_per_worker,
        max_attempts: 3,
        log_dir: out.join("logs"),
        reply_timeout: DEFAULT_REPLY_TIMEOUT,
    };

    // 1. Persistent worker vs. one process per frame.
    let pool = RenderPool::new(blender.clone(), script.clone(), setup.clone(), pool_config(u32::MAX));
    let frames: Vec<_> = (0..o.frames).map(|i| frame(i, &hands, &camera, &hdri, out)).collect::<Result<_>>()?;
    let persistent = pool.render(frames.clone(), |_| {})?;
    let start = Instant::now();
    for f in &frames {
        let mut worker = Worker::spawn(&blender, &script, "process per frame", &out.join("logs/per-frame.log"), DEFAULT_REPLY_TIMEOUT)?;
        worker.setup(&setup)?;
        worker.render(f)?;
        worker.shutdown();
    }
    let per_process = start.elapsed().as_secs_f64();
    println!(
        "1. {} frames: persistent worker {:.2} s ({:.1} frames/s), one process per frame {:.2} s ({:.2} frames/s): {:.1}× faster",
        o.frames,
        persistent.wall_s,
        o.frames as f64 / persistent.wall_s,
        per_process,
        o.frames as f64 / per_process,
        per_process / persistent.wall_s
    );

    // 2. Orchestration overhead.
    let frames = (0..o.overhead_frames).map(|i| frame(i, &hands, &camera, &hdri, out).expect("frame"));
    let mut first_done = None;
    let mut steady_render_s = 0.0;
    let start = Instant::now();
    let summary = pool.render(frames, |event| {
        if let PoolEvent::FrameRendered { done, .. } = event {
            match first_done {
                None => first_done = Some(Instant::now()),
                Some(_) => steady_render_s += done.render_s.iter().sum::<f64>(),
            }
        }
    })?;
    let steady_wall = first_done.map_or(0.0, |t| start.elapsed().as_secs_f64() - (t - start).as_secs_f64());
    println!(
        "2. {} frames: wall {:.2} s / render {:.2} s = {:.3} (start-up and scene build included); \
         after the first frame {:.3}",
        summary.frames,
        summary.wall_s,
        summary.render_s,
        summary.wall_s / summary.render_s,
        steady_wall / steady_render_s
    );

    // 3. Memory of one long-lived worker.
    let mut rss = Vec::new();
    let frames = (0..o.memory_frames).map(|i| frame(i, &hands, &camera, &hdri, out).expect("frame"));
    RenderPool::new(blender.clone(), script.clone(), setup.clone(), pool_config(u32::MAX)).render(frames, |event| {
        if let PoolEvent::FrameRendered { done, .. } = event {
            rss.push(done.rss_bytes.unwrap_or(0));
        }
    })?;
    let mib = |frame: usize| rss.get(frame - 1).map_or(f64::NAN, |b| *b as f64 / (1 << 20) as f64);
    println!(
        "3. worker resident memory: frame 1 {:.0} MiB, frame 100 {:.0} MiB, frame {} {:.0} MiB",
        mib(1),
        mib(100.min(rss.len())),
        rss.len(),
        mib(rss.len())
    );
    Ok(())
}
