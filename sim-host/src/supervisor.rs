//! Agent processes: spawned as `columba agent …` (the same binary), in their own process group so
//! a terminal's Ctrl-C reaches only the host, with a parent-death signal so they never outlive
//! it, and with every inherited descriptor closed at exec but the one the transport hands down. Reaped when they exit; stopped with
//! SIGTERM then SIGKILL; never left behind (Drop kills what is still running).
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// One agent process.
pub struct AgentProc {
    pub agent: usize,
    pub uavs: std::ops::Range<usize>,
    pub incarnation: u32,
    pub pid: u32,
    /// The cores the kernel lets it run on, read back after the spawn.
    pub cpus: Vec<usize>,
    child: Option<Child>,
    pub exit: Option<ExitStatus>,
}

impl AgentProc {
    pub fn running(&self) -> bool {
        self.child.is_some() && self.exit.is_none()
    }
}

/// How an agent process starts besides its argv: its core, the environment it is given, and the
/// one descriptor it inherits.
#[derive(Default)]
pub struct Launch {
    pub placement: Option<crate::placement::ChildPlacement>,
    pub env: Vec<(&'static str, String)>,
    pub keep_fd: Option<i32>,
    /// A command to run the agent under, which execs it in its own process (`ip netns exec NS`,
    /// `taskset`, `nice`): its process is the agent's.
    pub launcher: Vec<String>,
}

#[derive(Default)]
pub struct Supervisor {
    pub agents: Vec<AgentProc>,
}

impl Supervisor {
    /// Spawns `exe args…` for agent `agent` running `uavs`.
    pub fn spawn(
        &mut self,
        exe: &std::path::Path,
        args: &[String],
        agent: usize,
        uavs: std::ops::Range<usize>,
        incarnation: u32,
        launch: Launch,
    ) -> std::io::Result<u32> {
        let mut cmd = launched(&launch.launcher, exe);
        cmd.args(args).stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::inherit());
        cmd.envs(launch.env);
        columba_os::ChildSetup { own_group: true, placement: launch.placement, keep_fd: launch.keep_fd }
            .install(&mut cmd);
        let child = cmd.spawn()?;
        let pid = child.id();
        // The exec has happened (spawn waits for it), so pre_exec's placement is in force.
        let cpus = crate::placement::cpus_of(pid).unwrap_or_default();
        let proc = AgentProc { agent, uavs, incarnation, pid, cpus, child: Some(child), exit: None };
        if let Some(slot) = self.agents.iter_mut().find(|a| a.agent == agent) {
            *slot = proc;
        } else {
            self.agents.push(proc);
        }
        Ok(pid)
    }

    /// Reaps agents that exited; returns the indices (into `agents`) of those newly exited.
    pub fn reap(&mut self) -> Vec<usize> {
        let mut out = Vec::new();
        for (k, a) in self.agents.iter_mut().enumerate() {
            if a.exit.is_none()
                && let Some(c) = a.child.as_mut()
                && let Ok(Some(st)) = c.try_wait()
            {
                a.exit = Some(st);
                out.push(k);
            }
        }
        out
    }

    /// Sends a signal to a running agent.
    pub fn signal(&self, k: usize, sig: i32) {
        let a = &self.agents[k];
        if a.running() {
            // A pid we spawned and have not reaped: our child.
            columba_os::kill(a.pid, sig);
        }
    }

    /// Waits for agent `k` to exit (after a SIGKILL) and records its status.
    pub fn wait_exit(&mut self, k: usize) {
        let a = &mut self.agents[k];
        if let Some(c) = a.child.as_mut()
            && a.exit.is_none()
        {
            a.exit = c.wait().ok();
        }
    }

    /// Waits up to `grace` for every agent to exit by itself, then SIGTERM, then SIGKILL.
    pub fn stop_all(&mut self, grace: Duration) {
        let wait_all = |s: &mut Supervisor, d: Duration| {
            let until = Instant::now() + d;
            while s.agents.iter().any(|a| a.running()) && Instant::now() < until {
                s.reap();
                std::thread::sleep(Duration::from_millis(2));
            }
            s.reap();
        };
        wait_all(self, grace);
        for k in 0..self.agents.len() {
            self.signal(k, columba_os::SIGTERM);
        }
        wait_all(self, Duration::from_millis(500));
        for k in 0..self.agents.len() {
            self.signal(k, columba_os::SIGKILL);
        }
        for a in &mut self.agents {
            if let Some(c) = a.child.as_mut()
                && a.exit.is_none()
            {
                a.exit = c.wait().ok();
            }
        }
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        for a in &mut self.agents {
            if let Some(c) = a.child.as_mut()
                && a.exit.is_none()
            {
                let _ = c.kill();
                a.exit = c.wait().ok();
            }
        }
    }
}

/// `exe`, or `launcher` with `exe` as its last argument (a command that execs it, e.g. `ip netns
/// exec NS`), as a command to add arguments to.
pub fn launched(launcher: &[String], exe: &std::path::Path) -> Command {
    match launcher.split_first() {
        Some((first, rest)) => {
            let mut c = Command::new(first);
            c.args(rest).arg(exe);
            c
        }
        None => Command::new(exe),
    }
}
