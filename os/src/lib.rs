//! `columba-os`: every OS-specific call of the runtime (clocks, futexes, shared mappings, CPU
//! affinity, scheduling, signals, the set-up of a spawned child), each a safe function around
//! one `unsafe` block with its safety argument beside it. The crates above it call no `libc`
//! for these themselves.
use std::sync::atomic::{AtomicU32, AtomicU64};
use std::time::Duration;

/// CLOCK_MONOTONIC in nanoseconds: one clock for every process on the machine, so stamps taken
/// by the host and by an agent can be subtracted.
pub fn mono_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// The CPU time of the calling thread (ns).
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; both clocks exist on Linux.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sets the calling thread's nice value (a lower priority for background threads); best effort.
pub fn set_thread_nice(nice: i32) {
    // SAFETY: setpriority on our own thread id; no memory is passed.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, nice) };
}

/// Futex calls on a 32-bit word. `shared`: the word lies in memory shared between processes
/// (else a private futex, cheaper, for threads of one process).
pub mod futex {
    use super::*;

    fn call(word: &AtomicU32, op: libc::c_int, val: u32, timeout: Option<Duration>, shared: bool) -> libc::c_long {
        let op = if shared { op } else { op | libc::FUTEX_PRIVATE_FLAG };
        let ts =
            timeout.map(|t| libc::timespec { tv_sec: t.as_secs() as libc::time_t, tv_nsec: t.subsec_nanos() as _ });
        let tsp = ts.as_ref().map_or(std::ptr::null(), |t| t as *const libc::timespec);
        // SAFETY: `word` is a live, 4-byte aligned atomic (a reference guarantees both) for the
        // whole call; the kernel only reads it (WAIT) or wakes its waiters (WAKE); `tsp` is null
        // or points to a timespec that outlives the call.
        unsafe { libc::syscall(libc::SYS_futex, word.as_ptr(), op, val, tsp, std::ptr::null::<u32>(), 0) }
    }

    /// How a [`wait`] ended.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Waited {
        /// Woken (or spuriously returned).
        Woken,
        /// The word did not hold the expected value: no sleep.
        Stale,
        /// The timeout passed.
        TimedOut,
        /// A signal interrupted the sleep.
        Interrupted,
    }

    /// Sleeps while `word` holds `expected`, until woken or `timeout` passed (None: no limit).
    pub fn wait(word: &AtomicU32, expected: u32, timeout: Option<Duration>, shared: bool) -> Waited {
        if call(word, libc::FUTEX_WAIT, expected, timeout, shared) == 0 {
            return Waited::Woken;
        }
        match std::io::Error::last_os_error().raw_os_error() {
            Some(libc::EAGAIN) => Waited::Stale,
            Some(libc::ETIMEDOUT) => Waited::TimedOut,
            _ => Waited::Interrupted,
        }
    }

    /// Wakes up to `n` waiters of `word`; returns how many were woken.
    pub fn wake(word: &AtomicU32, n: u32, shared: bool) -> usize {
        call(word, libc::FUTEX_WAKE, n.min(i32::MAX as u32), None, shared).max(0) as usize
    }
}

/// A file mapped shared and read-write, accessed only through atomics (a tick gate).
pub struct SharedMap {
    ptr: *mut u8,
    len: usize,
}

// SAFETY: the mapping is memory shared with other processes anyway; it is only ever accessed
// through the atomics `u32_at` and `u64_at` hand out, from any thread.
unsafe impl Send for SharedMap {}
// SAFETY: as above: every access to the mapping is atomic.
unsafe impl Sync for SharedMap {}

impl SharedMap {
    /// Maps the first `len` bytes of `file` (opened read-write, at least `len` long).
    pub fn map(file: &std::fs::File, len: usize) -> std::io::Result<SharedMap> {
        use std::os::fd::AsRawFd;
        if len == 0 {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, "an empty mapping"));
        }
        // SAFETY: mapping `len` bytes of a file we hold open, shared, read-write; the kernel
        // picks the address, so no existing memory is replaced.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        Ok(SharedMap { ptr: ptr.cast(), len })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The 32-bit word at byte `off` (a multiple of 4, inside the mapping).
    pub fn u32_at(&self, off: usize) -> &AtomicU32 {
        assert!(off.is_multiple_of(4) && off + 4 <= self.len, "word at {off} of a {}-byte mapping", self.len);
        // SAFETY: in bounds and aligned (the mapping is page aligned and `off` a multiple of 4),
        // valid for the life of `self`, and only ever accessed atomically.
        unsafe { &*(self.ptr.add(off) as *const AtomicU32) }
    }

    /// The 64-bit word at byte `off` (a multiple of 8, inside the mapping).
    pub fn u64_at(&self, off: usize) -> &AtomicU64 {
        assert!(off.is_multiple_of(8) && off + 8 <= self.len, "word at {off} of a {}-byte mapping", self.len);
        // SAFETY: as for `u32_at`, with 8-byte alignment.
        unsafe { &*(self.ptr.add(off) as *const AtomicU64) }
    }
}

impl Drop for SharedMap {
    fn drop(&mut self) {
        // SAFETY: unmapping our own mapping; no reference handed out outlives `self`.
        unsafe { libc::munmap(self.ptr.cast(), self.len) };
    }
}

/// CPU affinity and scheduling.
pub mod cpu {
    fn set_of(cpus: &[usize]) -> libc::cpu_set_t {
        // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET only writes bits below CPU_SETSIZE.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cpus.iter().filter(|&&c| c < libc::CPU_SETSIZE as usize) {
                libc::CPU_SET(c, &mut set);
            }
            set
        }
    }

    /// The cores process (or thread) `pid` may run on (0: the caller), as the kernel has them.
    pub fn cpus_of(pid: u32) -> std::io::Result<Vec<usize>> {
        // SAFETY: a zeroed cpu_set_t filled by sched_getaffinity, read with CPU_ISSET in bounds.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(pid as libc::pid_t, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok((0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect())
        }
    }

    /// Pins the calling thread to `cpus`.
    pub fn pin_self(cpus: &[usize]) -> std::io::Result<()> {
        let set = set_of(cpus);
        // SAFETY: a valid cpu_set_t for this thread.
        if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(())
    }

    /// A core (and, for agents, SCHED_BATCH) for a child to take between fork and exec
    /// ([`crate::ChildSetup`]).
    #[derive(Clone, Copy)]
    pub struct Placement {
        set: libc::cpu_set_t,
        batch: bool,
    }

    impl Placement {
        /// Core `cpu` and SCHED_BATCH (so a child woken on its parent's core does not preempt it).
        pub fn new(cpu: usize) -> Placement {
            Placement { set: set_of(&[cpu]), batch: true }
        }

        /// Core `cpu` only.
        pub fn core(cpu: usize) -> Placement {
            Placement { set: set_of(&[cpu]), batch: false }
        }

        /// Async-signal-safe: system calls on the calling process; failures are ignored.
        pub(crate) fn apply(&self) {
            // SAFETY: sched_setaffinity and sched_setscheduler on this process with valid
            // arguments; SCHED_BATCH at priority 0 needs no privilege.
            unsafe {
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.set);
                if self.batch {
                    let param = libc::sched_param { sched_priority: 0 };
                    libc::sched_setscheduler(0, libc::SCHED_BATCH, &param);
                }
            }
        }
    }
}

/// Anonymous shared memory (a `memfd`, close-on-exec) of `len` zero bytes whose size is sealed:
/// no process, not even one that reopens it through `/proc`, can shrink or grow it, so a mapping
/// of it never faults; there is no path another user could open.
pub fn sealed_memory(name: &str, len: u64) -> std::io::Result<std::fs::File> {
    use std::os::fd::FromRawFd;
    let cname = std::ffi::CString::new(name).map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
    // SAFETY: memfd_create with a NUL-terminated name; a non-negative result is a new descriptor
    // that nothing else owns, handed to the File.
    let file = unsafe {
        let fd = libc::memfd_create(cname.as_ptr(), libc::MFD_CLOEXEC | libc::MFD_ALLOW_SEALING);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        std::fs::File::from_raw_fd(fd)
    };
    file.set_len(len)?;
    let seals = libc::F_SEAL_SHRINK | libc::F_SEAL_GROW | libc::F_SEAL_SEAL;
    // SAFETY: fcntl on a descriptor `file` owns.
    if unsafe { libc::fcntl(std::os::fd::AsRawFd::as_raw_fd(&file), libc::F_ADD_SEALS, seals) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(file)
}

/// The inherited descriptor `fd` if it is memory made by [`sealed_memory`] (its size sealed): a
/// duplicate the caller owns (close-on-exec). Anything else (closed, a file, unsealed) is refused.
pub fn inherited_sealed_memory(fd: i32) -> std::io::Result<std::fs::File> {
    use std::os::fd::FromRawFd;
    let want = libc::F_SEAL_SHRINK | libc::F_SEAL_GROW;
    // SAFETY: F_GET_SEALS only reads the descriptor's seals; on a descriptor that is not open it
    // fails with EBADF, on one that is not a memfd with EINVAL.
    let seals = unsafe { libc::fcntl(fd, libc::F_GET_SEALS) };
    if seals < 0 {
        return Err(std::io::Error::last_os_error());
    }
    if seals & want != want {
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, "memory whose size is not sealed"));
    }
    // SAFETY: F_DUPFD_CLOEXEC makes a new descriptor, owned by nothing else, for the File.
    let dup = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 3) };
    if dup < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: `dup` is a fresh descriptor we own.
    Ok(unsafe { std::fs::File::from_raw_fd(dup) })
}

/// What a spawned child does to itself between fork and exec: death with its parent (even a
/// SIGKILLed one), none of the parent's descriptors past stderr (iceoryx2 opens files and
/// sockets without O_CLOEXEC), optionally its own process group (the terminal's Ctrl-C then goes
/// to the parent alone, which stops it), a core, and one descriptor it keeps (`keep_fd`).
#[derive(Clone, Copy, Default)]
pub struct ChildSetup {
    pub own_group: bool,
    pub placement: Option<cpu::Placement>,
    pub keep_fd: Option<i32>,
}

impl ChildSetup {
    /// Installs the set-up on `cmd`.
    pub fn install(self, cmd: &mut std::process::Command) {
        use std::os::unix::process::CommandExt;
        // SAFETY: the closure makes only async-signal-safe system calls (setpgid,
        // sched_setaffinity, sched_setscheduler, prctl, close_range, fcntl) and allocates nothing.
        unsafe {
            cmd.pre_exec(move || {
                if self.own_group {
                    libc::setpgid(0, 0);
                }
                if let Some(p) = &self.placement {
                    p.apply();
                }
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, libc::CLOSE_RANGE_CLOEXEC);
                if let Some(fd) = self.keep_fd {
                    libc::fcntl(fd, libc::F_SETFD, 0);
                }
                Ok(())
            });
        }
    }
}

/// Signals the runtime sends.
pub const SIGKILL: i32 = libc::SIGKILL;
pub const SIGTERM: i32 = libc::SIGTERM;

/// Sends `sig` to process `pid`; whether it was delivered.
pub fn kill(pid: u32, sig: i32) -> bool {
    // SAFETY: kill(2) takes plain integers; a pid we spawned and have not reaped names our child.
    unsafe { libc::kill(pid as libc::pid_t, sig) == 0 }
}

/// `open(2)`'s flag that refuses a symbolic link as the last component of the path.
pub const O_NOFOLLOW: i32 = libc::O_NOFOLLOW;

/// Fills `buf` from the kernel's cryptographically secure random source (`getrandom`).
pub fn random_bytes(buf: &mut [u8]) -> std::io::Result<()> {
    let mut done = 0;
    while done < buf.len() {
        // SAFETY: getrandom writes at most `buf.len() - done` bytes into the rest of `buf`.
        let n = unsafe { libc::getrandom(buf[done..].as_mut_ptr().cast(), buf.len() - done, 0) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e);
        }
        done += n as usize;
    }
    Ok(())
}

/// The effective user id of this process.
pub fn euid() -> u32 {
    // SAFETY: geteuid takes nothing and cannot fail.
    unsafe { libc::geteuid() }
}

/// Opens (creating it with mode 0600 if missing) the file at `path` for a lock, never through a
/// symbolic link (`O_NOFOLLOW`).
pub fn open_lock_file(path: &std::path::Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
}

/// Takes an exclusive `flock` on `file` without waiting: false if another open file holds one.
pub fn try_lock_exclusive(file: &std::fs::File) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a descriptor `file` owns for the duration of the call.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) { Ok(false) } else { Err(e) }
}

/// The parent process's id.
pub fn parent_pid() -> u32 {
    // SAFETY: getppid takes nothing and cannot fail.
    unsafe { libc::getppid() as u32 }
}

/// Ignores SIGTERM from now on (a test double that will not stop).
pub fn ignore_sigterm() {
    // SAFETY: setting a signal's disposition to SIG_IGN installs no handler code.
    unsafe { libc::signal(libc::SIGTERM, libc::SIG_IGN) };
}

/// Raises the soft limit on open files to the hard limit (the host holds ~10 descriptors per
/// UAV); best effort.
pub fn raise_fd_limit() {
    let mut rl = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit and setrlimit with a valid struct we own.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut rl) == 0 && rl.rlim_cur < rl.rlim_max {
            rl.rlim_cur = rl.rlim_max;
            libc::setrlimit(libc::RLIMIT_NOFILE, &rl);
        }
    }
}

/// A descriptor to [`poll`]: whether readable and writable are wanted; `ready` set by it.
#[derive(Debug, Clone, Copy)]
pub struct PollFd {
    pub fd: i32,
    pub read: bool,
    pub write: bool,
    pub ready: bool,
}

/// Waits up to `timeout_ms` (−1: no limit) until one of `fds` is ready (readable or writable as
/// asked, or closed); sets each `ready`. Returns how many are.
pub fn poll(fds: &mut [PollFd], timeout_ms: i32) -> usize {
    let mut p: Vec<libc::pollfd> = fds
        .iter()
        .map(|f| {
            let events = if f.read { libc::POLLIN } else { 0 } | if f.write { libc::POLLOUT } else { 0 };
            libc::pollfd { fd: f.fd, events, revents: 0 }
        })
        .collect();
    // SAFETY: `p` is a valid array of `p.len()` pollfds that outlives the call.
    let n = unsafe { libc::poll(p.as_mut_ptr(), p.len() as libc::nfds_t, timeout_ms) };
    for (f, q) in fds.iter_mut().zip(&p) {
        f.ready = q.revents != 0;
    }
    n.max(0) as usize
}

/// Runs the calling thread at idle priority (`SCHED_IDLE`: only when nothing else wants the
/// core); best effort.
pub fn set_thread_idle() {
    // SAFETY: sched_setscheduler on the calling thread with a valid parameter; SCHED_IDLE needs
    // no privilege, and a failure only leaves the thread as it was.
    unsafe {
        let param = libc::sched_param { sched_priority: 0 };
        libc::sched_setscheduler(0, libc::SCHED_IDLE, &param);
    }
}

/// A counter in the kernel that other threads signal and a poller waits on (`eventfd`, close on
/// exec, non-blocking): a thread that cannot touch a waiter's own primitives wakes it through
/// this descriptor.
#[derive(Debug)]
pub struct EventFd(std::os::fd::OwnedFd);

impl EventFd {
    pub fn new() -> std::io::Result<EventFd> {
        use std::os::fd::FromRawFd;
        // SAFETY: eventfd takes no pointers; a non-negative result is a descriptor we now own.
        let fd = unsafe { libc::eventfd(0, libc::EFD_CLOEXEC | libc::EFD_NONBLOCK) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `fd` is a fresh descriptor owned by nobody else.
        Ok(EventFd(unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) }))
    }

    /// Makes the descriptor readable (until [`EventFd::drain`]).
    pub fn signal(&self) {
        use std::os::fd::AsRawFd;
        let one = 1u64;
        // SAFETY: writes 8 bytes from a u64 we own to our descriptor; a full counter (EAGAIN)
        // leaves it readable, which is all a signal needs.
        unsafe { libc::write(self.0.as_raw_fd(), (&one as *const u64).cast(), 8) };
    }

    /// Makes it unreadable again; whether it was signalled.
    pub fn drain(&self) -> bool {
        use std::os::fd::AsRawFd;
        let mut n = 0u64;
        // SAFETY: reads at most 8 bytes into a u64 we own; non-blocking, so an unsignalled
        // descriptor returns EAGAIN at once.
        unsafe { libc::read(self.0.as_raw_fd(), (&mut n as *mut u64).cast(), 8) == 8 }
    }

    pub fn raw(&self) -> i32 {
        use std::os::fd::AsRawFd;
        self.0.as_raw_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;

    #[test]
    fn an_event_fd_is_readable_from_its_signal_to_its_drain() {
        let e = EventFd::new().unwrap();
        let readable = |e: &EventFd| {
            let mut p = [PollFd { fd: e.raw(), read: true, write: false, ready: false }];
            poll(&mut p, 0) == 1
        };
        assert!(!readable(&e) && !e.drain());
        e.signal();
        e.signal();
        assert!(readable(&e));
        assert!(e.drain());
        assert!(!readable(&e) && !e.drain());
    }

    #[test]
    fn clocks_move_forward() {
        let (a, c) = (mono_ns(), thread_cpu_ns());
        let mut x = 0u64;
        for k in 0..1_000_000u64 {
            x = x.wrapping_add(k * k);
        }
        std::hint::black_box(x);
        assert!(mono_ns() > a);
        assert!(thread_cpu_ns() > c);
    }

    #[test]
    fn a_futex_waiter_is_woken_and_a_stale_wait_returns_at_once() {
        let w = std::sync::Arc::new(AtomicU32::new(0));
        // The word no longer holds the value: no sleep.
        assert_eq!(futex::wait(&w, 1, Some(Duration::from_secs(5)), false), futex::Waited::Stale);
        // A timeout passes.
        let t = std::time::Instant::now();
        assert_eq!(futex::wait(&w, 0, Some(Duration::from_millis(20)), false), futex::Waited::TimedOut);
        assert!(t.elapsed() >= Duration::from_millis(15));
        let w2 = w.clone();
        let h = std::thread::spawn(move || {
            while w2.load(Ordering::Acquire) == 0 {
                futex::wait(&w2, 0, Some(Duration::from_secs(5)), false);
            }
        });
        std::thread::sleep(Duration::from_millis(20));
        w.store(1, Ordering::Release);
        futex::wake(&w, u32::MAX, false);
        h.join().unwrap();
    }

    #[test]
    fn a_shared_map_is_seen_through_a_second_mapping() {
        let dir = std::env::temp_dir().join(format!("columba-os-test-{}", std::process::id()));
        let f = std::fs::OpenOptions::new().read(true).write(true).create_new(true).open(&dir).unwrap();
        f.set_len(4096).unwrap();
        let (a, b) = (SharedMap::map(&f, 4096).unwrap(), SharedMap::map(&f, 4096).unwrap());
        a.u32_at(8).store(7, Ordering::Release);
        a.u64_at(16).store(1 << 40, Ordering::Release);
        assert_eq!(b.u32_at(8).load(Ordering::Acquire), 7);
        assert_eq!(b.u64_at(16).load(Ordering::Acquire), 1 << 40);
        assert!(std::panic::catch_unwind(|| a.u32_at(4094).load(Ordering::Relaxed)).is_err());
        std::fs::remove_file(&dir).unwrap();
    }

    #[test]
    fn sealed_memory_cannot_be_resized_even_reopened_and_only_it_is_taken_as_inherited() {
        use std::os::fd::AsRawFd;
        let f = sealed_memory("columba-os-test", 4096).unwrap();
        let m = SharedMap::map(&f, 4096).unwrap();
        m.u32_at(0).store(5, Ordering::Release);
        // Reopened through /proc as another process of this user could: still no resize.
        let again = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(format!("/proc/self/fd/{}", f.as_raw_fd()))
            .unwrap();
        assert!(again.set_len(0).is_err());
        assert!(again.set_len(8192).is_err());
        assert_eq!(again.metadata().unwrap().len(), 4096);
        assert_eq!(m.u32_at(0).load(Ordering::Acquire), 5);
        let dup = inherited_sealed_memory(f.as_raw_fd()).unwrap();
        assert_ne!(dup.as_raw_fd(), f.as_raw_fd());
        assert_eq!(SharedMap::map(&dup, 4096).unwrap().u32_at(0).load(Ordering::Acquire), 5);
        // A plain file, an unsealed memfd-like file and a closed descriptor are refused.
        let plain = std::env::temp_dir().join(format!("columba-os-seal-{}", std::process::id()));
        let p = std::fs::OpenOptions::new().read(true).write(true).create_new(true).open(&plain).unwrap();
        assert!(inherited_sealed_memory(p.as_raw_fd()).is_err());
        std::fs::remove_file(&plain).unwrap();
        assert!(inherited_sealed_memory(1 << 20).is_err());
    }

    #[test]
    fn random_bytes_fill_the_buffer_and_differ() {
        let (mut a, mut b) = ([0u8; 16], [0u8; 16]);
        random_bytes(&mut a).unwrap();
        random_bytes(&mut b).unwrap();
        assert_ne!(a, b);
        assert_ne!(a, [0; 16]);
    }

    #[test]
    fn the_callers_cores_are_known_and_pinning_to_them_works() {
        let cpus = cpu::cpus_of(0).unwrap();
        assert!(!cpus.is_empty());
        cpu::pin_self(&cpus[..1]).unwrap();
        assert_eq!(cpu::cpus_of(0).unwrap(), cpus[..1]);
        cpu::pin_self(&cpus).unwrap();
    }
}
