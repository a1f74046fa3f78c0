//! One worker process: Blender running `worker.py`, spoken to over its stdin and stdout.

use std::fs::{File, OpenOptions};
use std::io::{self, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Stdio};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};

use super::protocol::{self, FrameDone, FrameRequest, Hello, Reply, SceneSetup};
use super::provision::{Blender, BLENDER_SERIES};

/// Why a worker could not start, build its scene or render a frame. Every variant that
/// involves a running worker names its log, where Blender's own output and Python
/// tracebacks are.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The Blender program could not be started at all (missing, not executable).
    #[error("cannot start Blender worker `{}`", program.display())]
    Spawn {
        /// What was run: a Blender executable, or a Python interpreter that has `bpy`.
        program: PathBuf,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// The worker's log could not be created or opened for appending; nothing was started.
    #[error("cannot open worker log {}", log.display())]
    Log {
        /// The log file, e.g. `worker-N.log` in the pool's log directory.
        log: PathBuf,
        /// The file system's error.
        #[source]
        source: io::Error,
    },
    /// The worker process ended (or closed its stdout) while a reply was awaited or a
    /// message written.
    #[error("Blender worker exited ({status}) {during}; see its log {}", log.display())]
    Exited {
        /// How it ended: `exit status 1`, or the signal that killed it.
        status: String,
        /// What synthgen was doing, e.g. `while rendering`; it completes the message.
        during: &'static str,
        /// The worker's log, with Blender's output and any Python traceback.
        log: PathBuf,
    },
    /// The pipe failed while the process still ran, or a reply was not a valid message (too
    /// long a header, JSON that does not parse as a [`Reply`]).
    #[error("lost the connection to the Blender worker {during}; see its log {}", log.display())]
    Io {
        /// What synthgen was doing, e.g. `while rendering`; it completes the message.
        during: &'static str,
        /// The worker's log, with Blender's output and any Python traceback.
        log: PathBuf,
        /// The I/O error; `InvalidData` for a malformed reply.
        #[source]
        source: io::Error,
    },
    /// The worker answered with a reply of the wrong kind, or a `frame_done` for another
    /// frame.
    #[error("Blender worker sent {got} {during}, expected {expected}; see its log {}", log.display())]
    Protocol {
        /// The reply received, in its `Debug` form.
        got: String,
        /// The reply that was wanted, e.g. `ready`.
        expected: &'static str,
        /// What synthgen was doing, e.g. `while rendering`; it completes the message.
        during: &'static str,
        /// The worker's log, with Blender's output and any Python traceback.
        log: PathBuf,
    },
    /// The worker's greeting reports a Blender outside [`BLENDER_SERIES`] or another protocol
    /// version: the Blender or the worker script does not match this synthgen.
    #[error(
        "the Blender worker runs Blender {found}, but synthgen needs {BLENDER_SERIES} (protocol {expected_protocol}, \
         worker has {protocol}); pass a Blender {BLENDER_SERIES} with --blender, or unset it to use synthgen's own"
    )]
    Version {
        /// The worker's `bpy.app.version_string`, e.g. `4.5.3 LTS`.
        found: String,
        /// The protocol version the worker script speaks.
        protocol: u32,
        /// This synthgen's [`protocol::PROTOCOL_VERSION`].
        expected_protocol: u32,
    },
    /// The worker script raised a Python exception and replied with an error.
    #[error("Blender worker failed {during}: {message}; traceback in its log {}", log.display())]
    Python {
        /// The exception's type and message, e.g. `RuntimeError: ...`.
        message: String,
        /// What synthgen was doing, e.g. `while rendering`; it completes the message.
        during: &'static str,
        /// The worker's log, with Blender's output and any Python traceback.
        log: PathBuf,
    },
    /// No reply came within the timeout, so the worker was killed.
    #[error("Blender worker did not answer within {} s {during}, so it was stopped; see its log {}", timeout.as_secs(), log.display())]
    Hung {
        /// What synthgen was doing, e.g. `while rendering`; it completes the message.
        during: &'static str,
        /// The wait that ran out, as given to [`Worker::spawn`].
        timeout: Duration,
        /// The worker's log, with Blender's output and any Python traceback.
        log: PathBuf,
    },
}

/// What the thread reading a worker's stdout passes on.
enum Incoming {
    Reply(Reply),
    /// The output ended (between messages, or before the greeting).
    Closed,
    Failed(io::Error),
}

/// How long a worker whose pipe broke is given to become reapable.
const EXIT_GRACE: Duration = Duration::from_secs(5);

/// A started worker.
///
/// Dropping it kills the process; [`Worker::shutdown`] asks it to exit first.
pub struct Worker {
    child: Child,
    stdin: BufWriter<ChildStdin>,
    /// Replies, read by a thread of their own so that waiting for one can time out.
    replies: Receiver<Incoming>,
    timeout: Duration,
    log: PathBuf,
    hello: Hello,
}

impl Worker {
    /// Starts `script` in `blender` with stderr appended to `log`, and waits for its greeting.
    /// Every wait for a reply (greeting, scene, frame) gives up after `timeout`: the worker
    /// is then killed and [`WorkerError::Hung`] returned.
    pub fn spawn(blender: &Blender, script: &Path, label: &str, log: &Path, timeout: Duration) -> Result<Worker, WorkerError> {
        let mut log_file = open_log(log)?;
        writeln!(log_file, "=== synthgen: starting {} ({label})", blender.program().display())
            .map_err(|source| WorkerError::Log { log: log.to_path_buf(), source })?;
        let mut command = blender.command(script);
        die_with_parent(&mut command);
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(log_file)
            .spawn()
            .map_err(|source| WorkerError::Spawn { program: blender.program().to_path_buf(), source })?;
        let stdin = BufWriter::new(child.stdin.take().expect("stdin is piped"));
        let stdout = BufReader::new(child.stdout.take().expect("stdout is piped"));
        let (sender, replies) = crossbeam_channel::unbounded();
        std::thread::spawn(move || read_replies(stdout, &sender));
        let mut worker = Worker {
            child,
            stdin,
            replies,
            timeout,
            log: log.to_path_buf(),
            hello: Hello { protocol: 0, pid: 0, blender_version: String::new(), devices: vec![] },
        };
        let during = "while starting";
        worker.hello = match worker.receive(during)? {
            Reply::Hello(hello) => hello,
            other => return Err(worker.unexpected(other, "a hello", during)),
        };
        let version_ok = worker.hello.blender_version.starts_with(&format!("{BLENDER_SERIES}."));
        if !version_ok || worker.hello.protocol != protocol::PROTOCOL_VERSION {
            return Err(WorkerError::Version {
                found: worker.hello.blender_version.clone(),
                protocol: worker.hello.protocol,
                expected_protocol: protocol::PROTOCOL_VERSION,
            });
        }
        Ok(worker)
    }

    /// What the worker said when it started (Blender version, Cycles devices).
    pub fn hello(&self) -> &Hello {
        &self.hello
    }

    /// The worker's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Its log file.
    pub fn log(&self) -> &Path {
        &self.log
    }

    /// Builds the scene; returns the worker's resident memory afterwards, if known.
    pub fn setup(&mut self, setup: &SceneSetup) -> Result<Option<u64>, WorkerError> {
        let during = "while building the scene";
        protocol::write_setup(&mut self.stdin, setup).map_err(|e| self.broken(e, during))?;
        match self.receive(during)? {
            Reply::Ready { rss_bytes, .. } => Ok(rss_bytes),
            other => Err(self.unexpected(other, "ready", during)),
        }
    }

    /// Renders one frame; its files are in place when this returns `Ok`.
    pub fn render(&mut self, frame: &FrameRequest) -> Result<FrameDone, WorkerError> {
        let during = "while rendering";
        protocol::write_frame(&mut self.stdin, frame).map_err(|e| self.broken(e, during))?;
        match self.receive(during)? {
            Reply::FrameDone(done) if done.frame_id == frame.frame_id => Ok(done),
            other => Err(self.unexpected(other, "frame_done for this frame", during)),
        }
    }

    /// Asks the worker to exit and waits for it.
    pub fn shutdown(mut self) {
        // A worker that already died has nothing to be told; Drop reaps it either way.
        let _ = protocol::write_quit(&mut self.stdin);
        let _ = self.child.wait();
    }

    fn receive(&mut self, during: &'static str) -> Result<Reply, WorkerError> {
        match self.replies.recv_timeout(self.timeout) {
            Ok(Incoming::Reply(reply)) => Ok(reply),
            Ok(Incoming::Closed) | Err(RecvTimeoutError::Disconnected) => Err(self.exited(during)),
            Ok(Incoming::Failed(e)) => Err(self.broken(e, during)),
            Err(RecvTimeoutError::Timeout) => {
                // Killing a process that exited a moment ago fails harmlessly.
                let _ = self.child.kill();
                let _ = self.child.wait();
                Err(WorkerError::Hung { during, timeout: self.timeout, log: self.log.clone() })
            }
        }
    }

    /// The error for a worker whose pipe broke: its exit status when it died, else the I/O
    /// error itself.
    ///
    /// A dying process closes its pipes a moment before it can be reaped, so a broken pipe
    /// waits briefly for the exit status instead of racing it.
    fn broken(&mut self, source: io::Error, during: &'static str) -> WorkerError {
        if source.kind() == io::ErrorKind::InvalidData {
            return WorkerError::Io { during, log: self.log.clone(), source };
        }
        let deadline = Instant::now() + EXIT_GRACE;
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) | Err(_) => return self.exited(during),
                Ok(None) if Instant::now() >= deadline => {
                    return WorkerError::Io { during, log: self.log.clone(), source };
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            }
        }
    }

    fn exited(&mut self, during: &'static str) -> WorkerError {
        let status = match self.child.wait() {
            Ok(status) => describe_status(status),
            Err(e) => format!("status unknown: {e}"),
        };
        WorkerError::Exited { status, during, log: self.log.clone() }
    }

    fn unexpected(&self, reply: Reply, expected: &'static str, during: &'static str) -> WorkerError {
        match reply {
            Reply::Error { message, .. } => WorkerError::Python { message, during, log: self.log.clone() },
            other => WorkerError::Protocol { got: format!("{other:?}"), expected, during, log: self.log.clone() },
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            // Killing a process that exited a moment ago fails harmlessly.
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// Makes the worker die when the thread that started it does (in particular when synthgen is
/// killed): an orphaned Blender would go on writing files into a scratch directory that a
/// resumed run has removed.
#[cfg(target_os = "linux")]
fn die_with_parent(command: &mut std::process::Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure runs in the child between fork and exec and only calls prctl,
    // which is async-signal-safe.
    unsafe {
        command.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_: &mut std::process::Command) {}

/// The worker's stdout: whatever Blender prints before the protocol's magic, then replies
/// until the stream ends. Runs on its own thread until then.
fn read_replies(mut stdout: BufReader<ChildStdout>, sender: &Sender<Incoming>) {
    match protocol::skip_to_magic(&mut stdout) {
        Ok(true) => {}
        Ok(false) => return drop(sender.send(Incoming::Closed)),
        Err(e) => return drop(sender.send(Incoming::Failed(e))),
    }
    loop {
        let incoming = match protocol::read_reply(&mut stdout) {
            Ok(Some(reply)) => Incoming::Reply(reply),
            Ok(None) => Incoming::Closed,
            Err(e) => Incoming::Failed(e),
        };
        let last = !matches!(incoming, Incoming::Reply(_));
        // A closed channel: the worker was dropped; nobody listens any more.
        if sender.send(incoming).is_err() || last {
            return;
        }
    }
}

fn open_log(log: &Path) -> Result<File, WorkerError> {
    if let Some(dir) = log.parent() {
        std::fs::create_dir_all(dir).map_err(|source| WorkerError::Log { log: log.to_path_buf(), source })?;
    }
    OpenOptions::new().create(true).append(true).open(log).map_err(|source| WorkerError::Log { log: log.to_path_buf(), source })
}

/// "exit status 1", or the signal that killed it ("signal 9 (SIGKILL)") on Unix.
fn describe_status(status: std::process::ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(signal) = status.signal() {
            let name = match signal {
                6 => " (SIGABRT)",
                9 => " (SIGKILL, e.g. out of memory)",
                11 => " (SIGSEGV)",
                15 => " (SIGTERM)",
                _ => "",
            };
            return format!("killed by signal {signal}{name}");
        }
    }
    status.to_string()
}
