//! Several workers rendering at once: threads split between them, workers recycled after a
//! bounded number of frames, failed frames retried on fresh workers.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Select, Sender};

use super::protocol::{FrameDone, FrameRequest, SceneSetup};
use super::provision::Blender;
use super::worker::{Worker, WorkerError};

/// How a [`RenderPool`] runs its workers.
#[derive(Debug, Clone, PartialEq)]
pub struct PoolConfig {
    /// Worker processes rendering at once.
    pub workers: usize,
    /// CPU threads of all workers together, split evenly between them.
    pub total_threads: usize,
    /// A worker is replaced after rendering this many frames: Blender's memory grows over
    /// thousands of renders even when datablocks are reused.
    pub frames_per_worker: u32,
    /// Tries per frame, each on a fresh worker, before the pool stops with an error.
    pub max_attempts: u32,
    /// Where `worker-N.log` files go (Blender's output, Python tracebacks).
    pub log_dir: PathBuf,
    /// A worker that sends no reply for this long (starting, building the scene, rendering
    /// one frame of every camera) is taken to hang: it is killed and the frame retried.
    pub reply_timeout: Duration,
}

/// Default [`PoolConfig::reply_timeout`]: far above any sane frame (minutes for 4K and
/// thousands of samples on a CPU), short enough that a hung worker does not stall a farm job.
pub const DEFAULT_REPLY_TIMEOUT: Duration = Duration::from_secs(30 * 60);

impl PoolConfig {
    /// Defaults for this machine: all its threads, one worker per four of them (Cycles
    /// scales well within a worker; several workers hide each other's scene sync and file
    /// writing), workers recycled every 500 frames, 3 tries per frame.
    pub fn for_machine(log_dir: PathBuf) -> PoolConfig {
        let total_threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        PoolConfig {
            workers: total_threads.div_ceil(4),
            total_threads,
            frames_per_worker: 500,
            max_attempts: 3,
            log_dir,
            reply_timeout: DEFAULT_REPLY_TIMEOUT,
        }
    }

    /// CPU threads each worker renders with.
    pub fn threads_per_worker(&self) -> usize {
        (self.total_threads / self.workers.max(1)).max(1)
    }

    /// The log file of worker slot `slot`.
    pub fn log_path(&self, slot: usize) -> PathBuf {
        self.log_dir.join(format!("worker-{slot}.log"))
    }
}

/// What happens in the pool, for progress display and measurements.
#[derive(Debug)]
pub enum PoolEvent {
    /// A worker process started (its scene is being built).
    WorkerStarted {
        /// The worker slot, below [`PoolConfig::workers`]; a slot starts a new worker when it
        /// recycles one or retries a frame.
        slot: usize,
        /// The new process's id.
        pid: u32,
        /// Its log file, `worker-N.log` for slot N, appended to by every worker of the slot.
        log: PathBuf,
    },
    /// A frame's files are written.
    FrameRendered {
        /// The slot whose worker rendered it.
        slot: usize,
        /// The worker's report: render times and memory.
        done: FrameDone,
    },
    /// A try at a frame failed; it is retried on a fresh worker.
    FrameFailed {
        /// The slot whose worker failed; that worker is killed.
        slot: usize,
        /// The [`FrameRequest::frame_id`] of the frame.
        frame_id: u64,
        /// Which try failed, counting from 1.
        attempt: u32,
        /// Why it failed.
        error: WorkerError,
    },
}

/// Why rendering stopped.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A frame failed [`PoolConfig::max_attempts`] times, each try on a fresh worker.
    #[error("frame {frame_id} failed {attempts} times on fresh Blender workers; see the worker log {}", log.display())]
    FrameFailed {
        /// The [`FrameRequest::frame_id`] of the frame.
        frame_id: u64,
        /// How many tries were made.
        attempts: u32,
        /// The log of the slot that made the last try.
        log: PathBuf,
        /// The last failure.
        #[source]
        last: WorkerError,
    },
    /// [`PoolConfig::workers`] is 0.
    #[error("the render pool has no workers; use at least one")]
    NoWorkers,
}

/// Totals over one [`RenderPool::render`] call.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoolSummary {
    /// Frames rendered; failed tries are not counted.
    pub frames: u64,
    /// Sum over frames and cameras of the workers' `render()` times, seconds.
    pub render_s: f64,
    /// Sum over frames of the workers' time from reading a frame to replying, seconds.
    pub busy_s: f64,
    /// Wall-clock seconds of the whole call, worker start-up included.
    pub wall_s: f64,
    /// Worker processes started (first starts, recycling and retries).
    pub worker_starts: u32,
    /// Largest worker resident memory reported, bytes.
    pub max_rss_bytes: Option<u64>,
}

/// Renders frames of one scene with several persistent workers.
pub struct RenderPool {
    blender: Blender,
    script: PathBuf,
    setup: SceneSetup,
    config: PoolConfig,
}

/// What a worker thread tells the pool's thread.
enum Message {
    Event(PoolEvent),
    Fatal(RenderError),
}

impl RenderPool {
    /// A pool whose workers run `script` in `blender` and build `setup` (its thread count is
    /// replaced by the pool's split).
    pub fn new(blender: Blender, script: PathBuf, mut setup: SceneSetup, config: PoolConfig) -> RenderPool {
        setup.render.threads = u32::try_from(config.threads_per_worker()).unwrap_or(u32::MAX);
        RenderPool { blender, script, setup, config }
    }

    /// The configuration the pool runs with.
    pub fn config(&self) -> &PoolConfig {
        &self.config
    }

    /// Renders every frame of `frames`, generated lazily as workers become free, calling
    /// `on_event` on this thread for each event. Stops at the first frame that fails
    /// `max_attempts` times (frames in flight on other workers are finished first).
    pub fn render(&self, frames: impl IntoIterator<Item = FrameRequest>, mut on_event: impl FnMut(&PoolEvent)) -> Result<PoolSummary, RenderError> {
        if self.config.workers == 0 {
            return Err(RenderError::NoWorkers);
        }
        let start = Instant::now();
        let mut frames = frames.into_iter();
        let mut summary = PoolSummary::default();
        let mut fatal = None;
        // A rendezvous channel: a frame is made only when a worker is ready to take it.
        let (job_tx, job_rx) = crossbeam_channel::bounded::<FrameRequest>(0);
        let (event_tx, event_rx) = crossbeam_channel::unbounded::<Message>();
        std::thread::scope(|scope| {
            for slot in 0..self.config.workers {
                let (jobs, events) = (job_rx.clone(), event_tx.clone());
                scope.spawn(move || Slot { pool: self, slot, worker: None }.serve(jobs, events));
            }
            drop((job_rx, event_tx));
            let mut job_tx = Some(job_tx);
            let mut next = frames.next();
            loop {
                let message = match (&job_tx, next.take()) {
                    (Some(tx), Some(job)) => {
                        let mut select = Select::new();
                        let send = select.send(tx);
                        select.recv(&event_rx);
                        let operation = select.select();
                        if operation.index() == send {
                            // Err: every worker thread has ended (after a fatal error).
                            if operation.send(tx, job).is_ok() {
                                next = frames.next();
                            }
                            continue;
                        }
                        next = Some(job);
                        operation.recv(&event_rx)
                    }
                    _ => {
                        job_tx = None; // no more frames: workers finish and exit
                        event_rx.recv()
                    }
                };
                match message {
                    Err(_) => break, // all workers have exited
                    Ok(Message::Event(event)) => {
                        summary.record(&event);
                        on_event(&event);
                    }
                    Ok(Message::Fatal(error)) => {
                        fatal.get_or_insert(error);
                        job_tx = None;
                        next = None;
                    }
                }
            }
        });
        summary.wall_s = start.elapsed().as_secs_f64();
        match fatal {
            Some(error) => Err(error),
            None => Ok(summary),
        }
    }
}

impl PoolSummary {
    fn record(&mut self, event: &PoolEvent) {
        match event {
            PoolEvent::WorkerStarted { .. } => self.worker_starts += 1,
            PoolEvent::FrameRendered { done, .. } => {
                self.frames += 1;
                self.render_s += done.render_s.iter().sum::<f64>();
                self.busy_s += done.total_s;
                self.max_rss_bytes = self.max_rss_bytes.max(done.rss_bytes);
            }
            PoolEvent::FrameFailed { .. } => {}
        }
    }
}

/// One worker thread's state: its current worker process and how many frames it served.
struct Slot<'a> {
    pool: &'a RenderPool,
    slot: usize,
    worker: Option<(Worker, u32)>,
}

impl Slot<'_> {
    fn serve(mut self, jobs: Receiver<FrameRequest>, events: Sender<Message>) {
        let config = &self.pool.config;
        for job in jobs {
            let mut attempt = 0;
            loop {
                attempt += 1;
                match self.try_render(&job, &events) {
                    Ok(done) => {
                        // The pool's thread only stops listening once every worker is gone.
                        let _ = events.send(Message::Event(PoolEvent::FrameRendered { slot: self.slot, done }));
                        break;
                    }
                    Err(error) => {
                        self.worker = None; // kills the process: the next try starts afresh
                        if attempt >= config.max_attempts {
                            let _ = events.send(Message::Fatal(RenderError::FrameFailed {
                                frame_id: job.frame_id,
                                attempts: attempt,
                                log: config.log_path(self.slot),
                                last: error,
                            }));
                            return;
                        }
                        let failed = PoolEvent::FrameFailed { slot: self.slot, frame_id: job.frame_id, attempt, error };
                        let _ = events.send(Message::Event(failed));
                    }
                }
            }
        }
        if let Some((worker, _)) = self.worker.take() {
            worker.shutdown();
        }
    }

    /// Renders on the current worker, first replacing it when it is missing or has served
    /// its quota.
    fn try_render(&mut self, job: &FrameRequest, events: &Sender<Message>) -> Result<FrameDone, WorkerError> {
        let config = &self.pool.config;
        let (worker, served) = match &mut self.worker {
            Some((worker, served)) if *served < config.frames_per_worker => (worker, served),
            _ => {
                if let Some((old, _)) = self.worker.take() {
                    old.shutdown();
                }
                let worker = self.start(&config.log_path(self.slot), events)?;
                let (worker, served) = self.worker.insert((worker, 0));
                (worker, served)
            }
        };
        let done = worker.render(job)?;
        *served += 1;
        Ok(done)
    }

    fn start(&self, log: &Path, events: &Sender<Message>) -> Result<Worker, WorkerError> {
        let pool = self.pool;
        let label = format!("worker slot {}, {} threads", self.slot, pool.setup.render.threads);
        let mut worker = Worker::spawn(&pool.blender, &pool.script, &label, log, pool.config.reply_timeout)?;
        let started = PoolEvent::WorkerStarted { slot: self.slot, pid: worker.pid(), log: log.to_path_buf() };
        let _ = events.send(Message::Event(started));
        worker.setup(&pool.setup)?;
        Ok(worker)
    }
}
