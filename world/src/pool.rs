//! Worker threads that run borrowed jobs: [`std::thread::scope`] without a thread spawned per
//! call. A tick runs two parallel stages; spawning threads for each would cost more than a small
//! swarm's whole tick, so [`Pool`] keeps its threads, and between jobs they spin for a short while
//! (the next stage usually comes sooner), then park.
use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{JoinHandle, Thread};
use std::time::{Duration, Instant};

/// Runs jobs side by side and returns when every one has finished.
pub trait Exec {
    /// Runs every job of `jobs` at once (at most [`Exec::width`] of them), the last on the
    /// calling thread; returns when all have returned. A job that panics is resumed here, after
    /// the others finished.
    fn run(&mut self, jobs: &mut [&mut (dyn FnMut() + Send)]);
    /// How many jobs [`Exec::run`] takes at once.
    fn width(&self) -> usize;
}

/// Every job on the calling thread, one after the other.
pub struct Serial;

impl Exec for Serial {
    fn run(&mut self, jobs: &mut [&mut (dyn FnMut() + Send)]) {
        for j in jobs {
            j();
        }
    }
    fn width(&self) -> usize {
        usize::MAX
    }
}

/// How long a thread waits for the other side before it parks: busy for [`BUSY`], then yielding
/// the core between looks (so that a waiter sharing a core with the thread it waits for does not
/// keep it off the core).
const SPIN: Duration = Duration::from_millis(1);
const BUSY: Duration = Duration::from_micros(20);

/// One look of a waiter that started at `t0`: spin, yield or park for up to `park`.
#[inline]
fn wait_a_little(t0: Instant, park: Duration) {
    let e = t0.elapsed();
    if e < BUSY {
        std::hint::spin_loop();
    } else if e < SPIN {
        std::thread::yield_now();
    } else {
        std::thread::park_timeout(park);
    }
}

/// A job with its lifetime erased: valid from the `posted` bump that announced it until the worker
/// stores the same value to `done` (see [`Pool::run`]).
type RawJob = *mut (dyn FnMut() + Send + 'static);

struct Slot {
    /// Bumped once per job posted to this worker.
    posted: AtomicU64,
    /// Set to `posted`'s value once that job returned.
    done: AtomicU64,
    job: UnsafeCell<Option<RawJob>>,
    panicked: AtomicBool,
    stop: AtomicBool,
    /// The thread waiting in `run`, to unpark when the job is done.
    caller: Mutex<Option<Thread>>,
}

// SAFETY: `job` is written only by `Pool::run` before it bumps `posted` (Release) and read only by
// the worker after it observed that bump (Acquire); `run` does not touch it again until the worker
// published `done` (Release, observed with Acquire). The job it points to is `Send`.
unsafe impl Sync for Slot {}
// SAFETY: as above; the raw pointer is only dereferenced under that protocol.
unsafe impl Send for Slot {}

struct Worker {
    slot: Arc<Slot>,
    thread: JoinHandle<()>,
}

/// `threads - 1` worker threads plus the calling thread.
pub struct Pool {
    workers: Vec<Worker>,
}

impl Pool {
    /// A pool that runs `threads` jobs at once (the caller's thread is one of them).
    pub fn new(threads: usize) -> Pool {
        let workers = (1..threads.max(1))
            .map(|k| {
                let slot = Arc::new(Slot {
                    posted: AtomicU64::new(0),
                    done: AtomicU64::new(0),
                    job: UnsafeCell::new(None),
                    panicked: AtomicBool::new(false),
                    stop: AtomicBool::new(false),
                    caller: Mutex::new(None),
                });
                let s = slot.clone();
                let thread = std::thread::Builder::new()
                    .name(format!("columba-tick-{k}"))
                    .spawn(move || serve(&s))
                    .expect("spawning a tick thread");
                Worker { slot, thread }
            })
            .collect();
        Pool { workers }
    }
}

/// A worker's loop: wait for a job, run it, say it is done.
fn serve(slot: &Slot) {
    let mut seen = 0;
    loop {
        let t0 = Instant::now();
        loop {
            if slot.stop.load(Ordering::Acquire) {
                return;
            }
            if slot.posted.load(Ordering::Acquire) != seen {
                break;
            }
            wait_a_little(t0, Duration::from_millis(50));
        }
        seen = slot.posted.load(Ordering::Acquire);
        // SAFETY: `run` stored the job before bumping `posted` (observed above with Acquire) and
        // keeps the job alive, untouched, until it observes `done == seen` below.
        let job = unsafe { (*slot.job.get()).expect("a posted job") };
        // SAFETY: see above; no other reference to the job exists while it runs here.
        if catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() })).is_err() {
            slot.panicked.store(true, Ordering::Relaxed);
        }
        let caller = slot.caller.lock().unwrap_or_else(|e| e.into_inner()).clone();
        slot.done.store(seen, Ordering::Release);
        if let Some(t) = caller {
            t.unpark();
        }
    }
}

impl Exec for Pool {
    fn width(&self) -> usize {
        self.workers.len() + 1
    }

    fn run(&mut self, jobs: &mut [&mut (dyn FnMut() + Send)]) {
        assert!(jobs.len() <= self.width(), "{} jobs for {} threads", jobs.len(), self.width());
        let Some((last, rest)) = jobs.split_last_mut() else { return };
        let me = std::thread::current();
        for (w, job) in self.workers.iter().zip(rest.iter_mut()) {
            let raw: *mut (dyn FnMut() + Send + '_) = &mut **job;
            // SAFETY: only the lifetime is erased; this function does not return before the
            // worker has finished with the job (the wait below), so the borrow outlives its use.
            let raw: RawJob = unsafe { std::mem::transmute(raw) };
            *w.slot.caller.lock().unwrap_or_else(|e| e.into_inner()) = Some(me.clone());
            // SAFETY: the worker is idle (its last job's `done` was observed), so nothing reads
            // `job` until the bump below publishes it.
            unsafe { *w.slot.job.get() = Some(raw) };
            w.slot.posted.fetch_add(1, Ordering::Release);
            w.thread.thread().unpark();
        }
        let mine = catch_unwind(AssertUnwindSafe(last));
        for w in &self.workers[..rest.len()] {
            let want = w.slot.posted.load(Ordering::Relaxed);
            let t0 = Instant::now();
            while w.slot.done.load(Ordering::Acquire) != want {
                wait_a_little(t0, Duration::from_millis(1));
            }
        }
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if self.workers[..rest.len()].iter().any(|w| w.slot.panicked.swap(false, Ordering::Relaxed)) {
            panic!("a tick thread panicked");
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        for w in &self.workers {
            w.slot.stop.store(true, Ordering::Release);
            w.thread.thread().unpark();
        }
        for w in self.workers.drain(..) {
            let _ = w.thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_runs_once_on_borrowed_data_and_the_pool_is_reused() {
        let mut pool = Pool::new(3);
        let mut data = vec![0u64; 3000];
        for round in 1..=50u64 {
            let (a, rest) = data.split_at_mut(1000);
            let (b, c) = rest.split_at_mut(1000);
            let fill = |s: &mut [u64]| s.iter_mut().for_each(|x| *x += round);
            let (mut ja, mut jb, mut jc) = (|| fill_slice(a, round), || fill_slice(b, round), || fill(c));
            pool.run(&mut [&mut ja, &mut jb, &mut jc]);
        }
        assert!(data.iter().all(|&x| x == (1..=50).sum::<u64>()));
        // Fewer jobs than threads.
        let mut hits = 0;
        pool.run(&mut [&mut || hits += 1]);
        assert_eq!(hits, 1);
    }

    fn fill_slice(s: &mut [u64], round: u64) {
        s.iter_mut().for_each(|x| *x += round);
    }

    #[test]
    fn a_panicking_job_is_resumed_after_the_others_finished() {
        let mut pool = Pool::new(2);
        let mut other = 0;
        let r = catch_unwind(AssertUnwindSafe(|| {
            let mut bad = || panic!("job");
            let mut good = || {
                std::thread::sleep(Duration::from_millis(20));
                other = 1;
            };
            pool.run(&mut [&mut bad, &mut good]);
        }));
        assert!(r.is_err());
        assert_eq!(other, 1);
        // The pool still works.
        let mut n = 0;
        let mut m = 0;
        pool.run(&mut [&mut || n += 1, &mut || m += 1]);
        assert_eq!((n, m), (1, 1));
    }
}
