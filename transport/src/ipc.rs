//! The iceoryx2 namespace of one run, shared by the host and its agents: the configuration
//! (a prefix and a root path unique to the run, so two runs never meet), the service and node
//! names, dead-node cleanup and the removal of every file the run created.
pub use columba_model::wire::Secret;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::os::unix::fs::MetadataExt;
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
        // Ids made in the same clock reading by two threads of one process differ by the count.
        static MADE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        let id =
            format!("{:x}-{:x}", std::process::id(), (t as u64).wrapping_add(n.wrapping_mul(0x9e37_79b1)) & 0xff_ffff);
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

    /// Host → agent: the agent's view batch of each tick.
    pub fn view_service(&self, agent: usize) -> String {
        format!("columba/{}/agent/{agent}/view", self.run_id)
    }
    /// Agent → host: the agent's command batch of each tick.
    pub fn cmd_service(&self, agent: usize) -> String {
        format!("columba/{}/agent/{agent}/cmd", self.run_id)
    }
    /// Host → agent wake-up after the agent's views of a tick are published.
    pub fn wake_service(&self, agent: usize) -> String {
        format!("columba/{}/agent/{agent}/wake", self.run_id)
    }
    /// Agent → host wake-up after the agent's commands of a tick are sent.
    pub fn done_service(&self, agent: usize) -> String {
        format!("columba/{}/agent/{agent}/done", self.run_id)
    }
    /// The run's info blackboard (host → agents: the run's facts, each agent's state).
    pub fn info_service(&self) -> String {
        format!("columba/{}/info", self.run_id)
    }
    /// The Unix socket of the `uds` baseline transport (under the run's prefix, so leftover
    /// checks see it).
    pub fn uds_socket(&self) -> PathBuf {
        PathBuf::from(format!("/dev/shm/{}uds.sock", self.prefix))
    }
    pub fn agent_node(agent: usize) -> String {
        format!("columba-agent-{agent}")
    }

    /// Whether `/dev/shm/<name>` is a file of this run: its prefix, then an iceoryx2 object (a
    /// 40-digit hash and its suffix) or the uds socket. (Run `a`'s prefix `cb_a_` also begins
    /// run `a_b`'s names, which are not its own.)
    fn is_own_shm_name(&self, name: &str) -> bool {
        let Some(rest) = name.strip_prefix(&self.prefix) else { return false };
        let hashed = rest.len() > 40
            && rest.as_bytes()[..40].iter().all(u8::is_ascii_hexdigit)
            && !rest.as_bytes()[40].is_ascii_hexdigit();
        hashed || rest == "uds.sock"
    }

    /// Files of this run still on disk: `/dev/shm/<prefix>*` and the root directory's entries.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if self.is_own_shm_name(&e.file_name().to_string_lossy()) {
                    out.push(e.path());
                }
            }
        }
        if self.root.exists() {
            out.push(self.root.clone());
        }
        out
    }

    /// Removes every file of the run that this user owns (a root that is a link or another
    /// user's is left alone). Only call when no process of the run is alive.
    pub fn remove_files(&self) {
        let me = columba_os::euid();
        let ours = |p: &std::path::Path| std::fs::symlink_metadata(p).is_ok_and(|m| m.uid() == me);
        let root = self.root_dir();
        if std::fs::symlink_metadata(&root).is_ok_and(|m| m.is_dir() && m.uid() == me) {
            let _ = std::fs::remove_dir_all(&root);
        }
        for p in self.leftovers() {
            if p != self.root && ours(&p) {
                let _ = std::fs::remove_file(p);
            }
        }
    }

    /// iceoryx2's management file of the run (`/dev/shm/<prefix><hash>_node.<version>.global_mgmt`),
    /// which iceoryx2 0.10 opens or creates, writable by everyone, with the first node.
    fn global_mgmt(&self) -> Vec<PathBuf> {
        self.leftovers().into_iter().filter(|p| p.to_string_lossy().ends_with(".global_mgmt")).collect()
    }

    /// Before this process creates a node of the run: refuses a management file that is a link or
    /// another user's (planted, it would let that user break every node of the run).
    pub fn check_global_mgmt(&self) -> Result<(), String> {
        let me = columba_os::euid();
        for p in self.global_mgmt() {
            let Ok(m) = std::fs::symlink_metadata(&p) else { continue };
            if !m.is_file() || m.uid() != me {
                return Err(format!(
                    "iceoryx2's management file of run `{}`, {}, is {}: remove it or choose another --run-id",
                    self.run_id,
                    p.display(),
                    if m.is_file() { format!("a file of uid {}", m.uid()) } else { "not a regular file".into() }
                ));
            }
        }
        Ok(())
    }

    /// After the run's first node: restricts the management file to this user (mode 0600;
    /// iceoryx2 0.10 makes it 0666 and has no setting for it), never through a link.
    pub fn restrict_global_mgmt(&self) -> Result<(), String> {
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        self.check_global_mgmt()?;
        for p in self.global_mgmt() {
            let f = std::fs::OpenOptions::new()
                .read(true)
                .custom_flags(columba_os::O_NOFOLLOW)
                .open(&p)
                .map_err(|e| format!("{}: {e}", p.display()))?;
            let m = f.metadata().map_err(|e| format!("{}: {e}", p.display()))?;
            if m.uid() == columba_os::euid() && m.mode() & 0o077 != 0 {
                f.set_permissions(std::fs::Permissions::from_mode(0o600))
                    .map_err(|e| format!("restricting {}: {e}", p.display()))?;
            }
        }
        Ok(())
    }

    /// Draws the run's secret and writes it to its root (mode 0600, created exclusively: a stale
    /// one of this user's is replaced). Only under the claim.
    fn write_secret(&self) -> Result<Secret, String> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let mut secret = Secret::default();
        columba_os::random_bytes(&mut secret).map_err(|e| format!("drawing the run's secret: {e}"))?;
        let path = self.root_dir().join(SECRET_FILE);
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.uid() == columba_os::euid() => {
                std::fs::remove_file(&path).map_err(|e| format!("{}: {e}", path.display()))?
            }
            Ok(m) => return Err(format!("{}: a file of uid {} in the run's root", path.display(), m.uid())),
            Err(_) => {}
        }
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(columba_os::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        writeln!(f, "{}", secret_hex(&secret)).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(secret)
    }

    /// The secret of the run that claimed this id (its [`SECRET_FILE`]), once its host wrote it.
    pub fn read_secret(&self) -> Result<Secret, String> {
        read_secret_file(&self.root_dir().join(SECRET_FILE))
    }

    /// Whether a host has claimed the run ([`RunSpace::claim`]): its root holds the lock file.
    pub fn claimed(&self) -> bool {
        std::fs::symlink_metadata(self.root_dir().join(LOCK_FILE)).is_ok_and(|m| m.is_file())
    }

    /// The root directory, without the trailing `/` (through which a link would be followed).
    fn root_dir(&self) -> PathBuf {
        PathBuf::from(self.root.to_string_lossy().trim_end_matches('/'))
    }

    /// Claims the run's id for this process: creates the root itself (mode 0700, never through a
    /// link) or takes over a stale one of this user's, and holds an exclusive lock on the id
    /// (`run.lock` in the root, `flock`) until the claim is dropped. Refuses, touching nothing, a
    /// root that is a link, not a directory, another user's or open to others, and an id that a
    /// live run holds.
    pub fn claim(&self) -> Result<RunClaim, String> {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt};
        let root = self.root_dir();
        let me = columba_os::euid();
        for _ in 0..CLAIM_TRIES {
            match std::fs::DirBuilder::new().mode(0o700).create(&root) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let m = std::fs::symlink_metadata(&root).map_err(|e| format!("{}: {e}", root.display()))?;
                    let why = if m.file_type().is_symlink() {
                        Some("is a symbolic link".to_string())
                    } else if !m.is_dir() {
                        Some("is not a directory".to_string())
                    } else if m.uid() != me {
                        Some(format!("belongs to uid {}", m.uid()))
                    } else if m.mode() & 0o077 != 0 {
                        Some(format!("is open to other users (mode {:o})", m.mode() & 0o777))
                    } else {
                        None
                    };
                    if let Some(why) = why {
                        return Err(format!(
                            "the root of run `{}`, {}, {why}: a run creates its root itself; remove it or choose \
                             another --run-id",
                            self.run_id,
                            root.display()
                        ));
                    }
                }
                Err(e) => return Err(format!("creating {}: {e}", root.display())),
            }
            let path = root.join(LOCK_FILE);
            let lock = columba_os::open_lock_file(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            if !columba_os::try_lock_exclusive(&lock).map_err(|e| format!("locking {}: {e}", path.display()))? {
                return Err(format!("run id `{}` is in use by a live run (it holds {})", self.run_id, path.display()));
            }
            // A run that ended meanwhile removed the root with its lock file: the lock must be the
            // file now at the path, or this claim would hold an orphan.
            let held = lock.metadata().map(|m| (m.dev(), m.ino())).ok();
            let now = std::fs::symlink_metadata(&path).map(|m| (m.dev(), m.ino())).ok();
            if held.is_some() && held == now {
                let secret = self.write_secret()?;
                return Ok(RunClaim { space: self.clone(), _lock: lock, secret });
            }
        }
        Err(format!("run id `{}`: its root kept changing while this run claimed it", self.run_id))
    }
}

/// The lock file of a run's id, in its root.
const LOCK_FILE: &str = "run.lock";
/// The run's secret, in its root: 32 hex digits, readable by the run's user only.
pub const SECRET_FILE: &str = "secret";
/// The environment variable in which the host hands the secret to the agents it spawns.
pub const SECRET_ENV: &str = "COLUMBA_RUN_SECRET";

/// A secret as 32 lowercase hex digits.
pub fn secret_hex(s: &Secret) -> String {
    s.iter().map(|b| format!("{b:02x}")).collect()
}

/// A secret from its 32 hex digits (surrounding white space ignored).
pub fn parse_secret(text: &str) -> Option<Secret> {
    let t = text.trim();
    if t.len() != 32 || !t.is_ascii() {
        return None;
    }
    let mut s = Secret::default();
    for (k, b) in s.iter_mut().enumerate() {
        *b = u8::from_str_radix(&t[2 * k..2 * k + 2], 16).ok()?;
    }
    Some(s)
}

/// Reads a secret file: never through a link, this user's, readable by nobody else, at most a
/// line long.
pub fn read_secret_file(path: &std::path::Path) -> Result<Secret, String> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(columba_os::O_NOFOLLOW)
        .open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let m = f.metadata().map_err(|e| format!("{}: {e}", path.display()))?;
    if m.uid() != columba_os::euid() || m.mode() & 0o077 != 0 {
        return Err(format!(
            "{}: a secret must be yours and readable by you only (uid {}, mode {:o})",
            path.display(),
            m.uid(),
            m.mode() & 0o777
        ));
    }
    let mut text = String::new();
    f.take(128).read_to_string(&mut text).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_secret(&text).ok_or_else(|| format!("{}: not a run secret (32 hex digits)", path.display()))
}
/// Claims retried when the root went away between creating it and locking it.
const CLAIM_TRIES: usize = 5;

/// A run's hold on its id ([`RunSpace::claim`]); dropping it releases the id.
#[derive(Debug)]
pub struct RunClaim {
    space: RunSpace,
    _lock: std::fs::File,
    secret: Secret,
}

impl RunClaim {
    pub fn space(&self) -> &RunSpace {
        &self.space
    }
    /// The run's secret (also in [`SECRET_FILE`] in its root).
    pub fn secret(&self) -> &Secret {
        &self.secret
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
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_claim_creates_an_owner_only_root_and_holds_the_id() {
        let s = RunSpace::generate();
        let c = s.claim().unwrap();
        let m = std::fs::symlink_metadata(s.root_dir()).unwrap();
        assert!(m.is_dir());
        assert_eq!(m.permissions().mode() & 0o777, 0o700);
        let lock = std::fs::symlink_metadata(s.root_dir().join(LOCK_FILE)).unwrap();
        assert_eq!(lock.permissions().mode() & 0o777, 0o600);
        // The secret: owner-only, the claim's, different for every claim.
        let secret = std::fs::symlink_metadata(s.root_dir().join(SECRET_FILE)).unwrap();
        assert_eq!(secret.permissions().mode() & 0o777, 0o600);
        assert_eq!(s.read_secret().unwrap(), *c.secret());
        let e = s.claim().unwrap_err();
        assert!(e.contains("in use by a live run"), "{e}");
        let first = *c.secret();
        drop(c);
        // Released: a stale root of this user's is taken over, with a new secret.
        let c = s.claim().unwrap();
        assert_ne!(*c.secret(), first);
        assert_eq!(s.read_secret().unwrap(), *c.secret());
        drop(c);
        s.remove_files();
        assert!(s.leftovers().is_empty(), "{:?}", s.leftovers());
    }

    #[test]
    fn a_root_that_is_a_link_or_open_to_others_is_refused_and_left_alone() {
        let s = RunSpace::generate();
        let target = std::env::temp_dir().join(format!("columba-target-{}", s.run_id));
        std::fs::create_dir_all(&target).unwrap();
        std::fs::write(target.join("keep"), b"x").unwrap();
        std::os::unix::fs::symlink(&target, s.root_dir()).unwrap();
        let e = s.claim().unwrap_err();
        assert!(e.contains("symbolic link"), "{e}");
        s.remove_files();
        assert!(target.join("keep").exists(), "the link's target was touched");
        std::fs::remove_file(s.root_dir()).unwrap();
        std::fs::create_dir(s.root_dir()).unwrap();
        std::fs::set_permissions(s.root_dir(), std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = s.claim().unwrap_err();
        assert!(e.contains("open to other users"), "{e}");
        std::fs::remove_dir(s.root_dir()).unwrap();
        std::fs::remove_dir_all(&target).unwrap();
    }

    #[test]
    fn secrets_read_back_and_a_readable_or_malformed_file_is_refused() {
        let s: Secret = std::array::from_fn(|k| (k * 17) as u8);
        assert_eq!(parse_secret(&format!(" {}\n", secret_hex(&s))), Some(s));
        assert_eq!(parse_secret("00"), None);
        assert_eq!(parse_secret(&"zz".repeat(16)), None);
        let p = std::env::temp_dir().join(format!("columba-secret-{}", std::process::id()));
        std::fs::write(&p, secret_hex(&s)).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(read_secret_file(&p).unwrap_err().contains("readable by you only"));
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(read_secret_file(&p), Ok(s));
        std::fs::write(&p, "x".repeat(1 << 20)).unwrap();
        assert!(read_secret_file(&p).unwrap_err().contains("not a run secret"));
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn run_ids_are_validated_and_names_are_namespaced() {
        assert!(RunSpace::new("").is_err());
        assert!(RunSpace::new("a/b").is_err());
        assert!(RunSpace::new(&"x".repeat(25)).is_err());
        let s = RunSpace::new("t-1").unwrap();
        assert_eq!(s.view_service(3), "columba/t-1/agent/3/view");
        assert!(s.prefix.starts_with("cb_t-1_"));
        assert_ne!(RunSpace::generate().run_id, "");
    }

    #[test]
    fn a_run_counts_as_its_own_only_its_files_not_those_of_an_id_it_begins() {
        let a = RunSpace::new("a").unwrap();
        let hash = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        assert!(a.is_own_shm_name(&format!("cb_a_{hash}_node.0_10_0.global_mgmt")));
        assert!(a.is_own_shm_name(&format!("cb_a_{hash}.data")));
        assert!(a.is_own_shm_name("cb_a_uds.sock"));
        assert!(!a.is_own_shm_name(&format!("cb_a_b_{hash}.data")), "run `a_b`'s");
        assert!(!a.is_own_shm_name(&format!("cb_a_{hash}1.data")), "a longer hash is another's");
        assert!(!a.is_own_shm_name("cb_b_uds.sock"));
    }

    #[test]
    fn the_management_file_is_restricted_to_its_user_and_a_foreign_kind_refused() {
        let s = RunSpace::generate();
        let claim = s.claim().unwrap();
        s.check_global_mgmt().unwrap();
        let node = NodeBuilder::new().config(&s.config()).create::<Svc>().unwrap();
        let files = s.global_mgmt();
        assert_eq!(files.len(), 1, "{:?}", s.leftovers());
        let mode = || std::fs::metadata(&files[0]).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(), 0o666, "as iceoryx2 0.10 makes it");
        s.restrict_global_mgmt().unwrap();
        assert_eq!(mode(), 0o600);
        // Another node of the run still opens it.
        let again = NodeBuilder::new().config(&s.config()).create::<Svc>().unwrap();
        drop((again, node));
        // A link in its place is refused, and not followed.
        let target = std::env::temp_dir().join(format!("columba-mgmt-{}", s.run_id));
        std::fs::write(&target, b"keep").unwrap();
        std::fs::remove_file(&files[0]).unwrap();
        std::os::unix::fs::symlink(&target, &files[0]).unwrap();
        assert!(s.check_global_mgmt().unwrap_err().contains("not a regular file"));
        drop(claim);
        s.remove_files();
        assert_eq!(std::fs::read(&target).unwrap(), b"keep");
        std::fs::remove_file(&target).unwrap();
        assert!(s.leftovers().is_empty(), "{:?}", s.leftovers());
    }
}
