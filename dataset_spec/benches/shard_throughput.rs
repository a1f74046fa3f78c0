//! Shard writing and reading throughput against the raw disk write rate, in one run:
//!
//! ```text
//! cargo bench -p dataset_spec --bench shard_throughput
//! BENCH_DIR=/data/scratch BENCH_SAMPLES=1000 cargo bench -p dataset_spec --bench shard_throughput
//! ```
//!
//! It writes one shard of `BENCH_SAMPLES` (default 1000, one real sequence) realistic
//! samples into `BENCH_DIR` (default the system temp dir), 3 times, then reads it back
//! with the page cache dropped for the file (cold: from disk) and kept (hot), then reads
//! and fully verifies it (every member decoded and checked). It reports MB/s and
//! samples/s for each, next to `dd if=/dev/zero bs=1M count=1024 conv=fdatasync` on the
//! same directory.
//!
//! A plain `harness = false` main rather than criterion: the figure of interest is one
//! multi-second, fsync-bound pass compared with one `dd` pass, not a statistical estimate
//! of a microsecond routine, and criterion's warm-up and sampling would multiply the
//! disk traffic without making the comparison better.

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::Layout;
use dataset_spec::verify::check_sample;
use dataset_spec::{shard_path, RgbFormat, Sample, ShardReader, ShardWriter, DEFAULT_VERTS_PER_HAND};

/// Realistic members: two 256×192 RGB PNGs of about 100 KB each (gradient plus 5 bits of
/// noise), depth and masks at the same size, 4023-vertex and 21-joint arrays, labels.
const LAYOUT: Layout = Layout { cameras: 2, format: RgbFormat::Png, width: 256, height: 192 };
/// Distinct samples generated; the shard cycles through them under new keys.
const DISTINCT: u32 = 20;

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn rekeyed(sample: &Sample, frame: u32) -> Sample {
    let mut out = Sample::new(common::key(0, frame));
    for (member, bytes) in sample.members() {
        out.insert(member, bytes.to_vec());
    }
    out
}

/// Asks the kernel to drop the file's cached pages (clean after fsync), so the next read
/// comes from the disk.
fn drop_cache(path: &Path) {
    use std::os::unix::io::AsRawFd;
    let file = std::fs::File::open(path).unwrap();
    // SAFETY: plain syscall on a valid, open file descriptor.
    let rc = unsafe { libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
    assert_eq!(rc, 0, "posix_fadvise failed");
}

/// CPU time (user + system) this process has used so far.
fn cpu_time() -> Duration {
    // SAFETY: getrusage only writes into the zeroed struct we pass.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        assert_eq!(libc::getrusage(libc::RUSAGE_SELF, &mut usage), 0);
        usage
    };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

/// Wall-clock and CPU time of one measured phase.
struct Phase {
    wall: Instant,
    cpu: Duration,
}

impl Phase {
    fn start() -> Self {
        Phase { wall: Instant::now(), cpu: cpu_time() }
    }

    /// Prints throughput by wall time (what a user waits for) and MB per CPU-second (what
    /// the code costs, independent of other load on the machine).
    fn report(self, what: &str, bytes: u64, samples: u64) {
        let secs = self.wall.elapsed().as_secs_f64();
        let cpu = (cpu_time() - self.cpu).as_secs_f64();
        println!(
            "{what:<28} {:>7.1} MB/s {:>6.0} samples/s | {:>7.1} MB per CPU-s | {:.1} MB, {samples} samples, {secs:.2} s wall, {cpu:.2} s CPU",
            bytes as f64 / 1e6 / secs,
            samples as f64 / secs,
            bytes as f64 / 1e6 / cpu,
            bytes as f64 / 1e6
        );
    }
}

/// Runs dd as asked and returns its own summary line.
fn dd_write(dir: &Path) -> String {
    let target = dir.join("dd-bench.tmp");
    let output = Command::new("dd")
        .arg("if=/dev/zero")
        .arg(format!("of={}", target.display()))
        .args(["bs=1M", "count=1024", "conv=fdatasync"])
        .output()
        .expect("dd runs");
    let _ = std::fs::remove_file(&target);
    let stderr = String::from_utf8_lossy(&output.stderr);
    stderr.lines().last().unwrap_or("dd printed nothing").to_owned()
}

fn main() {
    let samples: u32 = env_or("BENCH_SAMPLES", 1000);
    let dir = tempfile::tempdir_in(env_or("BENCH_DIR", std::env::temp_dir())).unwrap();
    let root = dir.path();

    let started = Instant::now();
    let distinct: Vec<Sample> = (0..DISTINCT).map(|f| common::sample_with_noise(common::key(0, f), LAYOUT, 5)).collect();
    let shard: Vec<Sample> = (0..samples).map(|f| rekeyed(&distinct[(f % DISTINCT) as usize], f)).collect();
    let sizes: Vec<String> = distinct[0].members().map(|(m, b)| format!("{m} {:.1} KB", b.len() as f64 / 1e3)).collect();
    println!("sample: {:.1} KB = {}", distinct[0].payload_len() as f64 / 1e3, sizes.join(", "));
    println!("(encoding {DISTINCT} distinct samples took {:.2} s; not part of the figures)", started.elapsed().as_secs_f64());

    let members = LAYOUT.members();
    let mut info = None;
    for run in 1..=3 {
        let phase = Phase::start();
        let mut writer = ShardWriter::create(root, 0, &members).unwrap();
        for sample in &shard {
            writer.write_sample(sample).unwrap();
        }
        let written = writer.finish().unwrap();
        phase.report(&format!("write (fsync'd), run {run}"), written.size, written.nsamples);
        info = Some(written);
    }
    let info = info.unwrap();
    let path = shard_path(root, 0);

    let read = |label: &str| {
        let phase = Phase::start();
        let mut reader = ShardReader::open(&path).unwrap();
        let mut count = 0;
        for sample in reader.by_ref() {
            sample.unwrap();
            count += 1;
        }
        let read_info = reader.finish().unwrap();
        assert_eq!((count, &read_info), (info.nsamples, &info));
        phase.report(label, info.size, count);
    };
    drop_cache(&path);
    read("read + md5, cold cache");
    read("read + md5, hot cache");

    let phase = Phase::start();
    let mut checked = 0;
    for sample in ShardReader::open(&path).unwrap() {
        let errors = check_sample(&sample.unwrap(), &members, DEFAULT_VERTS_PER_HAND);
        assert!(errors.is_empty(), "{errors:?}");
        checked += 1;
    }
    phase.report("read + decode all (verify)", info.size, checked);

    println!("dd write, same directory:    {}", dd_write(root));
}
