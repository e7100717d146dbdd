//! Worker threads that run borrowed jobs: [`std::thread::scope`] without a thread spawned per
//! call. A tick runs two parallel stages; spawning threads for each would cost more than a small
//! swarm's whole tick, so [`Pool`] keeps its threads, and between jobs they spin for a short while
//! (the next stage usually comes sooner), then park. Each worker may own a state `T` built on its
//! own thread (a sharded host's pinned core and its shared-memory ports, which must not leave the
//! thread that opened them); its jobs get it.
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

/// How long a thread waits for the other side before it parks: busy for [`BUSY`], then, in a pool
/// made by [`Pool::with_state`], yielding the core between looks until [`SPIN`] (so that a waiter
/// sharing a core with the thread it waits for does not keep it off the core). A pool made by
/// [`Pool::new`] (a tick's threads, an agent's batch threads) parks right after [`BUSY`]: on a
/// 2-core VM a thread yielding in a loop slows the serial work on the other core.
const SPIN: Duration = Duration::from_millis(1);
const BUSY: Duration = Duration::from_micros(20);

/// One look of a waiter that started at `t0`: spin, yield until `spin`, or park for up to `park`.
#[inline]
fn wait_a_little(t0: Instant, spin: Duration, park: Duration) {
    let e = t0.elapsed();
    if e < BUSY {
        std::hint::spin_loop();
    } else if e < spin {
        std::thread::yield_now();
    } else {
        std::thread::park_timeout(park);
    }
}

/// A job with its lifetime erased: valid from the `posted` bump that announced it until the worker
/// stores the same value to `done` (see [`Pool::run_with`]).
type RawJob<T> = *mut (dyn FnMut(&mut T) + Send + 'static);

/// A job of a worker with state `T`.
pub type Job<'a, T> = dyn FnMut(&mut T) + Send + 'a;

struct Slot<T> {
    /// Bumped once per job posted to this worker.
    posted: AtomicU64,
    /// Set to `posted`'s value once that job returned.
    done: AtomicU64,
    job: UnsafeCell<Option<RawJob<T>>>,
    panicked: AtomicBool,
    stop: AtomicBool,
    /// The thread waiting in `run`, to unpark when the job is done.
    caller: Mutex<Option<Thread>>,
    /// Until when a waiting worker yields (see [`SPIN`]).
    spin: Duration,
}

// SAFETY: `job` is written only by `Pool::run` before it bumps `posted` (Release) and read only by
// the worker after it observed that bump (Acquire); `run` does not touch it again until the worker
// published `done` (Release, observed with Acquire). The job it points to is `Send`.
unsafe impl<T> Sync for Slot<T> {}
// SAFETY: as above; the raw pointer is only dereferenced under that protocol.
unsafe impl<T> Send for Slot<T> {}

struct Worker<T> {
    slot: Arc<Slot<T>>,
    thread: JoinHandle<()>,
}

/// `threads - 1` worker threads, each with its own state `T`, plus the calling thread.
pub struct Pool<T = ()> {
    workers: Vec<Worker<T>>,
    /// Until when the caller yields while it waits (see [`SPIN`]).
    spin: Duration,
}

impl Pool {
    /// A pool that runs `threads` jobs at once (the caller's thread is one of them).
    pub fn new(threads: usize) -> Pool {
        match Pool::build(threads, "columba-tick", BUSY, |_| Ok::<(), std::convert::Infallible>(())) {
            Ok(p) => p,
            Err(e) => match e {},
        }
    }
}

impl<T: 'static> Pool<T> {
    /// A pool of the calling thread alone (no worker, so no state is built).
    pub fn caller_only() -> Pool<T> {
        Pool { workers: Vec::new(), spin: SPIN }
    }

    /// A pool of `threads - 1` workers named `name-k`, worker `k` (1, 2, …) with the state
    /// `init(k)` built on its own thread; the first error of an `init` is returned (after every
    /// started worker ended).
    pub fn with_state<E: Send + 'static>(
        threads: usize,
        name: &str,
        init: impl Fn(usize) -> Result<T, E> + Send + Sync + 'static,
    ) -> Result<Pool<T>, E> {
        Pool::build(threads, name, SPIN, init)
    }

    /// [`Pool::with_state`] whose waiters yield until `spin`.
    fn build<E: Send + 'static>(
        threads: usize,
        name: &str,
        spin: Duration,
        init: impl Fn(usize) -> Result<T, E> + Send + Sync + 'static,
    ) -> Result<Pool<T>, E> {
        let init = Arc::new(init);
        let mut pool = Pool { workers: Vec::new(), spin };
        for k in 1..threads.max(1) {
            let slot = Arc::new(Slot {
                posted: AtomicU64::new(0),
                done: AtomicU64::new(0),
                job: UnsafeCell::new(None),
                panicked: AtomicBool::new(false),
                stop: AtomicBool::new(false),
                caller: Mutex::new(None),
                spin,
            });
            let (s, init) = (slot.clone(), init.clone());
            let (tx, rx) = std::sync::mpsc::channel();
            let thread = std::thread::Builder::new()
                .name(format!("{name}-{k}"))
                .spawn(move || match init(k) {
                    Ok(mut state) => {
                        drop(init);
                        let _ = tx.send(None);
                        serve(&s, &mut state)
                    }
                    Err(e) => {
                        let _ = tx.send(Some(e));
                    }
                })
                .expect("spawning a pool thread");
            match rx.recv() {
                Ok(None) => pool.workers.push(Worker { slot, thread }),
                Ok(Some(e)) => {
                    let _ = thread.join();
                    return Err(e);
                }
                Err(_) => {
                    // `init` panicked: the thread is gone; so is the pool.
                    let r = thread.join();
                    drop(pool);
                    resume_unwind(r.err().unwrap_or_else(|| Box::new("a pool thread ended at start")));
                }
            }
        }
        Ok(pool)
    }

    /// How many jobs [`Pool::run_with`] takes at once.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `jobs[k]` on worker `k + 1` with its state and `here` on the calling thread, all at
    /// once; returns when all have returned. A job that panics is resumed here, after the others
    /// finished.
    pub fn run_with(&mut self, jobs: &mut [&mut Job<'_, T>], here: &mut dyn FnMut()) {
        assert!(jobs.len() < self.threads(), "{} jobs for {} workers", jobs.len(), self.workers.len());
        let me = std::thread::current();
        for (w, job) in self.workers.iter().zip(jobs.iter_mut()) {
            let raw: *mut Job<'_, T> = &mut **job;
            // SAFETY: only the lifetime is erased; this function does not return before the
            // worker has finished with the job (the wait below), so the borrow outlives its use.
            let raw: RawJob<T> = unsafe { std::mem::transmute(raw) };
            *w.slot.caller.lock().unwrap_or_else(|e| e.into_inner()) = Some(me.clone());
            // SAFETY: the worker is idle (its last job's `done` was observed), so nothing reads
            // `job` until the bump below publishes it.
            unsafe { *w.slot.job.get() = Some(raw) };
            w.slot.posted.fetch_add(1, Ordering::Release);
            w.thread.thread().unpark();
        }
        let mine = catch_unwind(AssertUnwindSafe(here));
        for w in &self.workers[..jobs.len()] {
            let want = w.slot.posted.load(Ordering::Relaxed);
            let t0 = Instant::now();
            while w.slot.done.load(Ordering::Acquire) != want {
                wait_a_little(t0, self.spin, Duration::from_millis(1));
            }
        }
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if self.workers[..jobs.len()].iter().any(|w| w.slot.panicked.swap(false, Ordering::Relaxed)) {
            panic!("a pool thread panicked");
        }
    }
}

/// A worker's loop: wait for a job, run it on the worker's state, say it is done.
fn serve<T>(slot: &Slot<T>, state: &mut T) {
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
            wait_a_little(t0, slot.spin, Duration::from_millis(50));
        }
        seen = slot.posted.load(Ordering::Acquire);
        // SAFETY: `run` stored the job before bumping `posted` (observed above with Acquire) and
        // keeps the job alive, untouched, until it observes `done == seen` below.
        let job = unsafe { (*slot.job.get()).expect("a posted job") };
        // SAFETY: see above; no other reference to the job exists while it runs here.
        if catch_unwind(AssertUnwindSafe(|| unsafe { (*job)(state) })).is_err() {
            slot.panicked.store(true, Ordering::Relaxed);
        }
        let caller = slot.caller.lock().unwrap_or_else(|e| e.into_inner()).clone();
        slot.done.store(seen, Ordering::Release);
        if let Some(t) = caller {
            t.unpark();
        }
    }
}

impl<T: 'static> Exec for Pool<T> {
    fn width(&self) -> usize {
        self.threads()
    }

    fn run(&mut self, jobs: &mut [&mut (dyn FnMut() + Send)]) {
        assert!(jobs.len() <= self.width(), "{} jobs for {} threads", jobs.len(), self.width());
        let Some((last, rest)) = jobs.split_last_mut() else { return };
        let mut wrapped: Vec<_> = rest.iter_mut().map(|j| move |_: &mut T| j()).collect();
        let mut refs: Vec<&mut Job<'_, T>> = wrapped.iter_mut().map(|j| j as _).collect();
        self.run_with(&mut refs, last);
    }
}

impl<T> Drop for Pool<T> {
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

    #[test]
    fn each_worker_keeps_the_state_built_on_its_own_thread() {
        let mut pool = Pool::with_state(3, "test-state", |k| Ok::<_, String>((k, std::thread::current().id(), 0u32)))
            .expect("every init succeeds");
        assert_eq!(pool.threads(), 3);
        let mut seen = vec![None; 2];
        for _ in 0..10 {
            let (a, b) = seen.split_at_mut(1);
            let mut jobs = [a, b].map(|slot| {
                move |st: &mut (usize, std::thread::ThreadId, u32)| {
                    st.2 += 1;
                    assert_eq!(st.1, std::thread::current().id(), "the job runs where its state was built");
                    slot[0] = Some((st.0, st.2));
                }
            });
            let mut refs: Vec<&mut Job<'_, (usize, std::thread::ThreadId, u32)>> =
                jobs.iter_mut().map(|j| j as _).collect();
            pool.run_with(&mut refs, &mut || ());
        }
        assert_eq!(seen, [Some((1, 10)), Some((2, 10))]);
    }

    #[test]
    fn a_failing_init_is_returned() {
        let r = Pool::with_state(4, "test-fail", |k| if k == 2 { Err(format!("worker {k}")) } else { Ok(()) });
        assert_eq!(r.err().as_deref(), Some("worker 2"));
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
