//! The iceoryx2 namespace of one run, shared by the host and its agents: the configuration
//! (a prefix and a root path unique to the run, so two runs never meet), the service and node
//! names, dead-node cleanup and the removal of every file the run created.
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::path::PathBuf;

/// The iceoryx2 service flavour used everywhere (inter-process, single-threaded ports).
pub type Svc = ipc::Service;

/// Node name of the host.
pub const HOST_NODE: &str = "columba-host";

/// Where a run's shared memory and files live.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunSpace {
    pub run_id: String,
    /// Prefix of every shared-memory object (`/dev/shm/<prefix>…`).
    pub prefix: String,
    /// iceoryx2 root path (node and service files); on tmpfs, it is much faster than disk.
    pub root: PathBuf,
}

impl RunSpace {
    /// The namespace of run `run_id` (letters, digits, `-`, `_`; at most 24: iceoryx2 puts a
    /// unix socket per listener under the root, and socket paths are limited to 107 bytes).
    pub fn new(run_id: &str) -> Result<RunSpace, String> {
        let ok = !run_id.is_empty()
            && run_id.len() <= 24
            && run_id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok {
            return Err(format!("invalid run id `{run_id}`: use 1 to 24 letters, digits, `-` or `_`"));
        }
        Ok(RunSpace {
            run_id: run_id.to_string(),
            prefix: format!("cb_{run_id}_"),
            root: PathBuf::from(format!("/dev/shm/cb-{run_id}/")),
        })
    }

    /// A fresh run id from the pid and the clock.
    pub fn generate() -> RunSpace {
        let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        let id = format!("{:x}-{:x}", std::process::id(), (t as u64) & 0xff_ffff);
        RunSpace::new(&id).expect("generated ids are valid")
    }

    /// The iceoryx2 configuration of this run (defaults otherwise; no config file is read).
    pub fn config(&self) -> Config {
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(self.prefix.as_bytes()).expect("valid prefix");
        let root = self.root.to_string_lossy();
        cfg.global.set_root_path(&Path::new(root.as_bytes()).expect("valid root path"));
        cfg
    }

    pub fn view_service(&self, uav: usize) -> String {
        format!("columba/{}/uav/{uav}/view", self.run_id)
    }
    pub fn cmd_service(&self, uav: usize) -> String {
        format!("columba/{}/uav/{uav}/cmd", self.run_id)
    }
    /// Host → agent wake-up after the agent's views of a tick are published.
    pub fn wake_service(&self, agent: usize) -> String {
        format!("columba/{}/agent/{agent}/wake", self.run_id)
    }
    /// Agent → host wake-up after the agent's commands of a tick are sent.
    pub fn done_service(&self, agent: usize) -> String {
        format!("columba/{}/agent/{agent}/done", self.run_id)
    }
    /// The Unix socket of the `uds` baseline transport (under the run's prefix, so leftover
    /// checks see it).
    pub fn uds_socket(&self) -> PathBuf {
        PathBuf::from(format!("/dev/shm/{}uds.sock", self.prefix))
    }
    pub fn agent_node(agent: usize) -> String {
        format!("columba-agent-{agent}")
    }

    /// Files of this run still on disk: `/dev/shm/<prefix>*` and the root directory's entries.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    out.push(e.path());
                }
            }
        }
        if self.root.exists() {
            out.push(self.root.clone());
        }
        out
    }

    /// Removes every file of the run. Only call when no process of the run is alive.
    pub fn remove_files(&self) {
        let _ = std::fs::remove_dir_all(&self.root);
        for p in self.leftovers() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Removes the stale resources of every dead node of the run; returns the names cleaned.
pub fn cleanup_dead_nodes(cfg: &Config) -> Vec<String> {
    let mut cleaned = Vec::new();
    let _ = Node::<Svc>::list(cfg, |st| {
        if let NodeState::Dead(view) = st {
            let name = view.details().as_ref().map(|d| d.name().as_str().to_string()).unwrap_or_default();
            if view.try_remove_stale_resources().is_ok() {
                cleaned.push(name);
            }
        }
        CallbackProgression::Continue
    });
    cleaned
}

/// Liveness of the nodes with a given name: (alive, dead) counts.
pub fn node_liveness(cfg: &Config, name: &str) -> (usize, usize) {
    let (mut alive, mut dead) = (0, 0);
    let _ = Node::<Svc>::list(cfg, |st| {
        let named = |d: &Option<iceoryx2::node::NodeDetails>| d.as_ref().is_some_and(|d| d.name().as_str() == name);
        match &st {
            NodeState::Alive(v) if named(v.details()) => alive += 1,
            NodeState::Dead(v) if named(v.details()) => dead += 1,
            _ => {}
        }
        CallbackProgression::Continue
    });
    (alive, dead)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_validated_and_names_are_namespaced() {
        assert!(RunSpace::new("").is_err());
        assert!(RunSpace::new("a/b").is_err());
        assert!(RunSpace::new(&"x".repeat(25)).is_err());
        let s = RunSpace::new("t-1").unwrap();
        assert_eq!(s.view_service(3), "columba/t-1/uav/3/view");
        assert!(s.prefix.starts_with("cb_t-1_"));
        assert_ne!(RunSpace::generate().run_id, "");
    }
}
