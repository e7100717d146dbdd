//! The run's info blackboard `columba/RUN/info` (docs/wire.md, "Run info"): the host writes the
//! run's facts and each agent's state; an agent reads them before its hello and for the verdict
//! on it, without the host doing anything per read.
use crate::ipc::{RunSpace, Svc};
use anyhow::{Context, Result};
use columba_model::info::{self as wi, AgentInfo, INFO_AGENT_KEY0, INFO_RUN_KEY, RunInfo, text};
use columba_model::wire::WIRE_VERSION;
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::blackboard::PortFactory as BoardFactory;
use std::time::{Duration, Instant};

/// Readers besides one per agent (monitors, a replaced agent not yet gone).
const SPARE_READERS: usize = 8;

/// The host's side: one entry handle per key. Fields drop in order: the handles, the writer, then
/// the service.
pub struct InfoBoard {
    run: EntryHandleMut<Svc, u64, RunInfo>,
    agents: Vec<EntryHandleMut<Svc, u64, AgentInfo>>,
    _writer: Writer<Svc, u64>,
    _svc: BoardFactory<Svc, u64>,
}

impl InfoBoard {
    /// Creates the run's blackboard on `node`: the run's entry (zero: not written yet) and one
    /// per agent.
    pub fn create(node: &Node<Svc>, space: &RunSpace, n_agents: usize) -> Result<InfoBoard> {
        let readers = n_agents + SPARE_READERS;
        let mut b = node
            .service_builder(&ServiceName::new(&space.info_service())?)
            .blackboard_creator::<u64>()
            .max_readers(readers)
            // The host, every reader, and a dead predecessor of each agent not yet cleaned up.
            .max_nodes(1 + readers + n_agents)
            .add::<RunInfo>(INFO_RUN_KEY, RunInfo::zeroed());
        for a in 0..n_agents {
            b = b.add::<AgentInfo>(INFO_AGENT_KEY0 + a as u64, AgentInfo::zeroed());
        }
        let svc = b.create().map_err(|e| anyhow::anyhow!("creating the run's info blackboard: {e:?}"))?;
        let writer = svc.writer_builder().create().map_err(|e| anyhow::anyhow!("the info writer: {e:?}"))?;
        let run = writer.entry::<RunInfo>(&INFO_RUN_KEY).map_err(|e| anyhow::anyhow!("the run's info entry: {e:?}"))?;
        let agents = (0..n_agents)
            .map(|a| {
                writer
                    .entry::<AgentInfo>(&(INFO_AGENT_KEY0 + a as u64))
                    .map_err(|e| anyhow::anyhow!("agent {a}'s info entry: {e:?}"))
            })
            .collect::<Result<_>>()?;
        Ok(InfoBoard { run, agents, _writer: writer, _svc: svc })
    }

    pub fn set_run(&self, info: &RunInfo) {
        self.run.update_with_copy(*info);
    }

    pub fn set_agent(&self, a: usize, info: &AgentInfo) {
        if let Some(e) = self.agents.get(a) {
            e.update_with_copy(*info);
        }
    }
}

/// An agent's side: the run's entry and its own.
pub struct InfoReader {
    run: EntryHandle<Svc, u64, RunInfo>,
    agent: Option<EntryHandle<Svc, u64, AgentInfo>>,
    reader: Reader<Svc, u64>,
    _svc: BoardFactory<Svc, u64>,
}

impl InfoReader {
    /// Opens the run's blackboard on `node` (the host created it).
    pub fn open(node: &Node<Svc>, space: &RunSpace) -> Result<InfoReader> {
        let svc = node
            .service_builder(&ServiceName::new(&space.info_service())?)
            .blackboard_opener::<u64>()
            .open()
            .map_err(|e| anyhow::anyhow!("opening the run's info blackboard: {e:?}"))?;
        let reader = svc.reader_builder().create().map_err(|e| anyhow::anyhow!("the info reader: {e:?}"))?;
        let run = reader.entry::<RunInfo>(&INFO_RUN_KEY).map_err(|e| anyhow::anyhow!("the run's info entry: {e:?}"))?;
        Ok(InfoReader { run, agent: None, reader, _svc: svc })
    }

    pub fn run(&self) -> RunInfo {
        *self.run.get()
    }

    /// Agent `a`'s entry (the first call opens it).
    pub fn agent(&mut self, a: usize) -> Result<AgentInfo> {
        if self.agent.is_none() {
            let e = self
                .reader
                .entry::<AgentInfo>(&(INFO_AGENT_KEY0 + a as u64))
                .with_context(|| format!("agent {a} has no entry in the run's info (the run has fewer agents)"))?;
            self.agent = Some(e);
        }
        Ok(*self.agent.as_ref().expect("opened above").get())
    }
}

/// How often an agent looks at its entry while it waits for the host.
const POLL: Duration = Duration::from_millis(2);

impl InfoReader {
    /// Waits (until `deadline`) for the run's facts, checks that the host speaks this protocol
    /// and that agent `a` of the run has exactly `uavs`, and returns the agent's entry.
    pub fn check(&mut self, a: usize, uavs: &[usize], deadline: Instant) -> Result<AgentInfo> {
        let run = loop {
            let r = self.run();
            if r.version != 0 {
                break r;
            }
            if Instant::now() >= deadline {
                anyhow::bail!("the host has not written the run's info");
            }
            std::thread::sleep(POLL);
        };
        if run.version != WIRE_VERSION {
            anyhow::bail!(
                "the host speaks protocol version {}, this agent {WIRE_VERSION}: they are of different columba releases",
                run.version
            );
        }
        if a >= run.n_agents as usize {
            anyhow::bail!(
                "run {} has {} agents (0-{}): there is no agent {a}",
                text(&run.run_id),
                run.n_agents,
                run.n_agents.saturating_sub(1)
            );
        }
        let me = self.agent(a)?;
        let theirs: Vec<usize> = (me.first_uav as usize..(me.first_uav + me.n_uavs) as usize).collect();
        if theirs != uavs {
            anyhow::bail!(
                "agent {a} of run {} flies UAVs {}-{} ({} UAVs per agent, {} in all), not {}",
                text(&run.run_id),
                me.first_uav,
                me.first_uav + me.n_uavs - 1,
                run.uavs_per_agent,
                run.n_uavs,
                range_text(uavs)
            );
        }
        Ok(me)
    }

    /// Waits (until `deadline`) for the host's verdict on agent `a`'s hello of incarnation
    /// `inc`, the entry's verdict count having been `seq` before it: Ok once accepted.
    pub fn wait_verdict(&mut self, a: usize, seq: u32, inc: u32, deadline: Instant) -> Result<()> {
        loop {
            let me = self.agent(a)?;
            if me.verdict_seq != seq && me.verdict_incarnation == inc {
                match me.verdict {
                    wi::VERDICT_ACCEPTED => return Ok(()),
                    wi::VERDICT_REFUSED => {
                        return Err(crate::link::HelloRefused {
                            reason: text(&me.verdict_reason),
                            text: text(&me.verdict_text),
                        }
                        .into());
                    }
                    _ => {}
                }
            }
            if Instant::now() >= deadline {
                anyhow::bail!(
                    "no verdict of the host on the hello of agent {a} (incarnation {inc}); a hello without the run's \
                     secret gets none: check the secret"
                );
            }
            std::thread::sleep(POLL);
        }
    }
}

/// The incarnation `me` says a hello must carry now.
pub fn expected(me: &AgentInfo) -> Result<u32> {
    match me.expect_incarnation {
        wi::NO_INCARNATION => {
            let why = match me.status {
                wi::AGENT_FINISHED => "the run is over",
                wi::AGENT_RESTARTING => "the host restarts it itself",
                _ if me.spawned == 1 => "the host starts it itself",
                _ => "it has no restart left",
            };
            anyhow::bail!("agent {} accepts no hello now: {why}", me.agent)
        }
        e => Ok(e),
    }
}

/// `FIRST-LAST` of a run of UAVs.
fn range_text(uavs: &[usize]) -> String {
    match (uavs.first(), uavs.last()) {
        (Some(f), Some(l)) if f == l => f.to_string(),
        (Some(f), Some(l)) => format!("{f}-{l}"),
        _ => "none".into(),
    }
}
