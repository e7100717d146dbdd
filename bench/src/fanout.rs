//! The machine's floor for a lockstep tick of P blocking processes: one parent wakes P forked
//! children through a pipe each (one byte), every child answers one byte on a shared pipe, the
//! parent reads all P answers. No payload, no controller, no iceoryx2: only the kernel wake-ups
//! and context switches that any design with one blocking process per agent pays every tick.
use anyhow::{Result, ensure};
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct FanOut {
    pub processes: usize,
    pub rounds: usize,
    /// Rounds per second (median round).
    pub rounds_per_s: f64,
    pub round_p50_us: f64,
    pub round_p99_us: f64,
}

fn pipe() -> Result<[libc::c_int; 2]> {
    let mut fds = [0; 2];
    // SAFETY: pipe(2) into an array we own.
    ensure!(unsafe { libc::pipe(fds.as_mut_ptr()) } == 0, "pipe: {}", std::io::Error::last_os_error());
    Ok(fds)
}

/// Runs `rounds` rounds (after 100 warm-up rounds) with `processes` children.
pub fn pipe_fanout(processes: usize, rounds: usize) -> Result<FanOut> {
    ensure!(processes > 0 && rounds > 0, "processes and rounds must be positive");
    let back = pipe()?;
    let mut to_child = Vec::with_capacity(processes);
    let mut pids = Vec::with_capacity(processes);
    for _ in 0..processes {
        let p = pipe()?;
        // SAFETY: the child only calls read, write and _exit (async-signal-safe) on descriptors
        // it inherited, then exits; it never returns into Rust code.
        let pid = unsafe { libc::fork() };
        ensure!(pid >= 0, "fork: {}", std::io::Error::last_os_error());
        if pid == 0 {
            let mut b = 0u8;
            // SAFETY: one-byte reads and writes into a byte we own.
            unsafe {
                libc::close(p[1]);
                libc::close(back[0]);
                // The write ends to the children forked before us: keep none, or closing them
                // in the parent would not end those children.
                for &fd in &to_child {
                    libc::close(fd);
                }
                while libc::read(p[0], (&raw mut b).cast(), 1) == 1 {
                    if libc::write(back[1], (&raw const b).cast(), 1) != 1 {
                        break;
                    }
                }
                libc::_exit(0);
            }
        }
        // SAFETY: closing our copy of the child's read end.
        unsafe { libc::close(p[0]) };
        to_child.push(p[1]);
        pids.push(pid);
    }
    // SAFETY: the parent keeps only the read end of the answer pipe.
    unsafe { libc::close(back[1]) };
    let mut buf = vec![0u8; processes];
    let mut round = || -> Result<()> {
        for &fd in &to_child {
            // SAFETY: a one-byte write from a byte we own.
            ensure!(unsafe { libc::write(fd, [1u8].as_ptr().cast(), 1) } == 1, "write to child");
        }
        let mut got = 0;
        while got < processes {
            // SAFETY: reading into our buffer within its bounds.
            let r = unsafe { libc::read(back[0], buf[got..].as_mut_ptr().cast(), processes - got) };
            ensure!(r > 0, "read answers: {}", std::io::Error::last_os_error());
            got += r as usize;
        }
        Ok(())
    };
    let result = (|| -> Result<Vec<u64>> {
        for _ in 0..100 {
            round()?;
        }
        let mut ns = Vec::with_capacity(rounds);
        for _ in 0..rounds {
            let t = Instant::now();
            round()?;
            ns.push(t.elapsed().as_nanos() as u64);
        }
        Ok(ns)
    })();
    for (&fd, &pid) in to_child.iter().zip(&pids) {
        // SAFETY: closing our write end ends the child's loop; then we reap it.
        unsafe {
            libc::close(fd);
            libc::waitpid(pid, std::ptr::null_mut(), 0);
        }
    }
    // SAFETY: closing our read end.
    unsafe { libc::close(back[0]) };
    let mut ns = result?;
    ns.sort_unstable();
    let q = |f: f64| ns[((ns.len() - 1) as f64 * f) as usize] as f64 / 1e3;
    let p50 = q(0.5);
    Ok(FanOut { processes, rounds, rounds_per_s: 1e6 / p50, round_p50_us: p50, round_p99_us: q(0.99) })
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_child_answers_every_round_and_is_reaped() {
        let f = super::pipe_fanout(4, 50).unwrap();
        assert_eq!(f.processes, 4);
        assert_eq!(f.rounds, 50);
        assert!(f.round_p50_us > 0.0 && f.round_p99_us >= f.round_p50_us);
    }
}
