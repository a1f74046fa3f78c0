//! A small parallel map for per-shard work (indexing, verifying).
//!
//! Written here rather than pulling in rayon: shards are few and large, so one shared
//! counter handing out indices to scoped threads is all the scheduling needed.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Applies `f` to every item on up to `threads` threads; results come back in item order.
pub fn map_parallel<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, items.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                let result = f(item);
                results.lock().expect("a worker panicked while storing a result")[i] = Some(result);
            });
        }
    });
    results.into_inner().expect("no worker holds the lock").into_iter().map(|r| r.expect("every item was processed")).collect()
}

/// The number of threads to use by default: the machine's available parallelism.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
