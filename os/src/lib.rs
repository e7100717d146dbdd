//! `columba-os`: the runtime's OS-specific calls, each a safe function around one `unsafe` block
//! with its safety argument next to it. Nothing else in the workspace calls `libc` for clocks.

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

#[cfg(test)]
mod tests {
    #[test]
    fn clocks_move_forward() {
        let (a, c) = (super::mono_ns(), super::thread_cpu_ns());
        let mut x = 0u64;
        for k in 0..1_000_000u64 {
            x = x.wrapping_add(k * k);
        }
        std::hint::black_box(x);
        assert!(super::mono_ns() > a);
        assert!(super::thread_cpu_ns() > c);
    }
}
