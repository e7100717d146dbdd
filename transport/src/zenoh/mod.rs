//! Agents on other machines: Eclipse Zenoh (the `zenoh` crate). The host's session listens
//! (`--listen`, a Zenoh endpoint such as `tcp/0.0.0.0:7447`); an agent's session connects to it
//! in client mode. Per agent the same batches as over shared memory (`model::batch`), as the
//! payload bytes of puts on key expressions scoped by run id:
//!
//! - `columba/RUN/agent/A/view`: the host's view batch of a tick (or a stop) for agent `A`;
//! - `columba/RUN/agent/A/cmd`: agent `A`'s command batch (its hellos first), with the agent
//!   session's Zenoh id as the put's attachment (the host ties a UAV's commands to the session
//!   that said its hello);
//! - liveliness tokens `columba/RUN/agent/A/alive` (an agent's session) and `columba/RUN/host`
//!   (the host's): a token disappears when its session closes or its link dies, so the host
//!   loses an agent, and an agent sees its host gone, without waiting for a deadline.
//!
//! Multicast scouting is off: a session meets only the endpoints it is given. A Zenoh
//! configuration file (`--zenoh-config`, JSON5, Zenoh's own format: TLS, access control,
//! timeouts) is the base the endpoints are added to.
pub mod agent;
pub mod host;

use anyhow::{Context, Result};
use std::path::PathBuf;

/// A loopback endpoint on a TCP port that is free now (for benchmarks and tests that run
/// several sessions one after another).
pub fn free_loopback_endpoint() -> Result<String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// The host's endpoint when none is given.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Where a run's Zenoh sessions meet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohOpts {
    /// The host listens on it; an agent connects to it.
    pub endpoint: String,
    /// A Zenoh configuration file the endpoint is added to.
    pub config_file: Option<PathBuf>,
}

impl Default for ZenohOpts {
    fn default() -> Self {
        ZenohOpts { endpoint: DEFAULT_ENDPOINT.into(), config_file: None }
    }
}

impl ZenohOpts {
    /// The session configuration: the file's (or Zenoh's defaults), multicast scouting off,
    /// and as `listen` the host's router listening on the endpoint, else a client connecting to it.
    pub fn config(&self, listen: bool) -> Result<::zenoh::Config> {
        let mut c = match &self.config_file {
            Some(f) => ::zenoh::Config::from_file(f)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("the Zenoh configuration {}", f.display()))?,
            None => ::zenoh::Config::default(),
        };
        let ep = serde_json::to_string(&[&self.endpoint]).expect("a string serialises");
        let set = |c: &mut ::zenoh::Config, k: &str, v: &str| {
            c.insert_json5(k, v).map_err(|e| anyhow::anyhow!("Zenoh configuration {k} = {v}: {e}"))
        };
        set(&mut c, "scouting/multicast/enabled", "false")?;
        if listen {
            set(&mut c, "mode", "\"router\"")?;
            set(&mut c, "listen/endpoints", &ep)?;
        } else {
            set(&mut c, "mode", "\"client\"")?;
            set(&mut c, "connect/endpoints", &ep)?;
        }
        Ok(c)
    }

    /// What an agent the host spawns is told: `--connect` and `--zenoh-config`.
    pub fn agent_args(&self) -> Vec<String> {
        let mut a = vec!["--connect".to_string(), self.endpoint.clone()];
        if let Some(f) = &self.config_file {
            a.extend(["--zenoh-config".to_string(), f.display().to_string()]);
        }
        a
    }
}

pub(crate) fn view_key(run: &str, a: usize) -> String {
    format!("columba/{run}/agent/{a}/view")
}
pub(crate) fn cmd_key(run: &str, a: usize) -> String {
    format!("columba/{run}/agent/{a}/cmd")
}
pub(crate) fn alive_key(run: &str, a: usize) -> String {
    format!("columba/{run}/agent/{a}/alive")
}
pub(crate) fn host_key(run: &str) -> String {
    format!("columba/{run}/host")
}

/// The agent of an `alive_key` (`columba/RUN/agent/A/alive`).
pub(crate) fn agent_of_alive_key(run: &str, key: &str) -> Option<usize> {
    key.strip_prefix(&format!("columba/{run}/agent/"))?.strip_suffix("/alive")?.parse().ok()
}

/// A payload's bytes as words (a batch is read in place from 8-aligned words); `None` when
/// they are not whole words or more than `max_words`.
pub(crate) fn words_of(p: &::zenoh::bytes::ZBytes, max_words: usize, out: &mut Vec<u64>) -> Option<()> {
    if p.len() > max_words * 8 {
        return None;
    }
    let b = p.to_bytes();
    if !b.len().is_multiple_of(8) {
        return None;
    }
    out.clear();
    out.extend(b.chunks_exact(8).map(|w| u64::from_ne_bytes(w.try_into().expect("8 bytes"))));
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_name_the_run_and_the_agent() {
        assert_eq!(view_key("r1", 3), "columba/r1/agent/3/view");
        assert_eq!(cmd_key("r1", 3), "columba/r1/agent/3/cmd");
        assert_eq!(agent_of_alive_key("r1", &alive_key("r1", 12)), Some(12));
        assert_eq!(agent_of_alive_key("r1", &alive_key("r2", 12)), None);
        assert_eq!(agent_of_alive_key("r1", "columba/r1/agent/x/alive"), None);
    }

    #[test]
    fn the_endpoint_goes_on_top_of_the_configuration_file() {
        let dir = std::env::temp_dir().join(format!("columba-zenoh-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("z.json5");
        std::fs::write(&f, "{ scouting: { multicast: { enabled: true } }, queries_default_timeout: 1234 }").unwrap();
        let o = ZenohOpts { endpoint: "tcp/127.0.0.1:9".into(), config_file: Some(f.clone()) };
        let c = o.config(false).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(c.get_json("connect/endpoints").unwrap(), "[\"tcp/127.0.0.1:9\"]");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("queries_default_timeout").unwrap(), "1234");
        let c = o.config(true).unwrap();
        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[\"tcp/127.0.0.1:9\"]");
        std::fs::write(&f, "{ not json").unwrap();
        assert!(o.config(true).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(o.agent_args()[..2], ["--connect", "tcp/127.0.0.1:9"]);
    }
}
