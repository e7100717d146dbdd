//! Reading a recording back: what `columba inspect` prints, and `columba replay`, which re-runs
//! the recorded scenario and seed in process and compares every UAV at every tick, bit for bit.
use super::{
    FaultEvent, LatencySummary, RecordError, ScenarioRecord, SummaryRecord, TOPIC_FAULTS, TOPIC_LATENCY_SUMMARY,
    TOPIC_SCENARIO, TOPIC_SUMMARY, TOPIC_UAVS, UavRecord, UavStates,
};
use columba_world::world::World;
use serde::Serialize;
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::Path;

/// A recording in memory.
pub struct Recording {
    pub path: String,
    data: Vec<u8>,
    decoder: RefCell<super::proto::Decoder>,
}

/// One channel of a recording.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
}

/// What `columba inspect` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Info {
    pub file: String,
    pub bytes: u64,
    pub scenario: ScenarioRecord,
    /// Simulated time of the last message (s).
    pub duration_s: f64,
    pub ticks: u64,
    pub n_uavs: usize,
    pub channels: Vec<ChannelInfo>,
    pub summary: Option<serde_json::Value>,
    pub latency: Option<LatencySummary>,
    pub faults: Vec<FaultEvent>,
}

/// The first place a replay differs from the recording.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Difference {
    pub tick: u64,
    /// None when the whole tick differs (missing, extra or a different UAV count).
    pub uav: Option<u32>,
    pub field: String,
    pub recorded: String,
    pub replayed: String,
    /// The recorded event to blame (or that none touched the UAV or its neighbours).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blame: Option<String>,
}

/// The result of `columba replay`.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    pub identical: bool,
    pub recorded_ticks: u64,
    pub replayed_ticks: u64,
    /// Ticks compared equal before the first difference (all of them when identical).
    pub ticks_matched: u64,
    pub first_difference: Option<Difference>,
    pub recorded_trajectory_hash: Option<String>,
    pub replayed_trajectory_hash: String,
    pub mode: String,
    /// The recorded flight was ended by a signal: replayed as far as it was recorded.
    pub interrupted: bool,
}

fn fmt_err(path: &str, message: impl std::fmt::Display) -> RecordError {
    RecordError::Format { path: path.to_string(), message: message.to_string() }
}

impl Recording {
    pub fn open(path: &Path) -> Result<Recording, RecordError> {
        let p = path.display().to_string();
        let data = std::fs::read(path).map_err(|source| RecordError::Io { path: p.clone(), source })?;
        Ok(Recording { path: p, data, decoder: RefCell::default() })
    }

    /// Every message in file order.
    pub fn for_each(
        &self,
        mut f: impl FnMut(&mcap::Message<'_>) -> Result<(), RecordError>,
    ) -> Result<(), RecordError> {
        for m in mcap::MessageStream::new(&self.data).map_err(|e| self.mcap(e))? {
            f(&m.map_err(|e| self.mcap(e))?)?;
        }
        Ok(())
    }

    fn mcap(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap { path: self.path.clone(), source }
    }

    /// Message `m` decoded by its channel's schema as a `T`.
    pub fn parse<T: serde::de::DeserializeOwned>(&self, m: &mcap::Message<'_>) -> Result<T, RecordError> {
        let topic = &m.channel.topic;
        let schema = m.channel.schema.as_ref().filter(|s| s.encoding == "protobuf").ok_or_else(|| {
            let v = self.version_hint();
            fmt_err(&self.path, format!("{topic}: not a protobuf channel{v}"))
        })?;
        self.decoder
            .borrow_mut()
            .decode(schema.id, &schema.name, &schema.data, &m.data)
            .map_err(|e| fmt_err(&self.path, format!("{topic}: {e}")))
    }

    /// What to say of a recording this version cannot read.
    fn version_hint(&self) -> &'static str {
        " (a recording of an older columba, before every channel was protobuf: read it with that version)"
    }

    /// The `/scenario` record (the first message of the file).
    pub fn scenario(&self) -> Result<ScenarioRecord, RecordError> {
        let mut out = None;
        for m in mcap::MessageStream::new(&self.data).map_err(|e| self.mcap(e))? {
            let m = m.map_err(|e| self.mcap(e))?;
            if m.channel.topic == TOPIC_SCENARIO {
                out = Some(self.parse(&m)?);
                break;
            }
        }
        out.ok_or_else(|| fmt_err(&self.path, "no /scenario message: not a columba recording"))
    }

    /// Channels, counts, duration, summary and faults.
    pub fn info(&self) -> Result<Info, RecordError> {
        let mut counts: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
        for m in mcap::MessageStream::new(&self.data).map_err(|e| self.mcap(e))? {
            let m = m.map_err(|e| self.mcap(e))?;
            let c = &m.channel;
            counts
                .entry(c.id)
                .or_insert_with(|| ChannelInfo {
                    topic: c.topic.clone(),
                    schema: c.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                    schema_encoding: c.schema.as_ref().map_or(String::new(), |s| s.encoding.clone()),
                    message_encoding: c.message_encoding.clone(),
                    messages: 0,
                })
                .messages += 1;
        }
        // Channels without messages are listed in the summary section.
        if let Ok(Some(s)) = mcap::read::Summary::read(&self.data) {
            for (id, c) in &s.channels {
                counts.entry(*id).or_insert_with(|| ChannelInfo {
                    topic: c.topic.clone(),
                    schema: c.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                    schema_encoding: c.schema.as_ref().map_or(String::new(), |s| s.encoding.clone()),
                    message_encoding: c.message_encoding.clone(),
                    messages: 0,
                });
            }
        }
        let mut scenario = None;
        let (mut summary, mut latency, mut faults) = (None, None, Vec::new());
        let (mut ticks, mut n_uavs, mut last_t) = (0u64, 0usize, 0.0f64);
        self.for_each(|m| {
            let topic = m.channel.topic.as_str();
            match topic {
                TOPIC_SCENARIO => scenario = Some(self.parse::<ScenarioRecord>(m)?),
                TOPIC_UAVS => {
                    ticks += 1;
                    let s = self.parse::<UavStates>(m)?;
                    last_t = last_t.max(s.t);
                    if n_uavs == 0 {
                        n_uavs = s.len();
                    }
                }
                TOPIC_SUMMARY => {
                    let s: SummaryRecord = self.parse(m)?;
                    let report = serde_json::from_str(&s.report)
                        .map_err(|e| fmt_err(&self.path, format!("{topic}: its report: {e}")))?;
                    summary = Some(report);
                }
                TOPIC_LATENCY_SUMMARY => latency = Some(self.parse(m)?),
                TOPIC_FAULTS => faults.push(self.parse(m)?),
                _ => {}
            }
            Ok(())
        })?;
        let scenario = scenario.ok_or_else(|| fmt_err(&self.path, "no /scenario message: not a columba recording"))?;
        faults.sort_by(|a: &FaultEvent, b: &FaultEvent| a.t.total_cmp(&b.t));
        if n_uavs == 0 {
            n_uavs = scenario.n_uavs;
        }
        Ok(Info {
            file: self.path.clone(),
            bytes: self.data.len() as u64,
            scenario,
            duration_s: last_t,
            ticks,
            n_uavs,
            channels: counts.into_values().collect(),
            summary,
            latency,
            faults,
        })
    }
}

fn bits_eq(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

/// The first field in which two records of the same UAV differ (floats compared bit for bit).
pub fn first_field_difference(rec: &UavRecord, now: &UavRecord) -> Option<(&'static str, String, String)> {
    let f = |name: &'static str, a: f64, b: f64| (!bits_eq(a, b)).then(|| (name, format!("{a:?}"), format!("{b:?}")));
    let (p, q) = (rec.position, now.position);
    let (v, w) = (rec.velocity, now.velocity);
    let floats = [
        f("position.x", p.x, q.x),
        f("position.y", p.y, q.y),
        f("position.z", p.z, q.z),
        f("velocity.x", v.x, w.x),
        f("velocity.y", v.y, w.y),
        f("velocity.z", v.z, w.z),
        f("speed", rec.speed, now.speed),
        f("heading", rec.heading, now.heading),
        f("climb_rate", rec.climb_rate, now.climb_rate),
    ];
    if let Some(d) = floats.into_iter().flatten().next() {
        return Some(d);
    }
    let dbg = |x: &dyn std::fmt::Debug| format!("{x:?}");
    if rec.mode != now.mode {
        return Some(("mode", dbg(&rec.mode), dbg(&now.mode)));
    }
    let (a, b) = (rec.temp_target, now.temp_target);
    let tt_eq = a.active == b.active && bits_eq(a.x, b.x) && bits_eq(a.y, b.y);
    if !tt_eq {
        return Some(("temp_target", dbg(&rec.temp_target), dbg(&now.temp_target)));
    }
    if rec.rank != now.rank {
        return Some(("rank", dbg(&rec.rank), dbg(&now.rank)));
    }
    if rec.informed != now.informed {
        return Some(("informed", dbg(&rec.informed), dbg(&now.informed)));
    }
    if rec.lost != now.lost {
        return Some(("lost", dbg(&rec.lost), dbg(&now.lost)));
    }
    if rec.id != now.id {
        return Some(("id", dbg(&rec.id), dbg(&now.id)));
    }
    None
}

/// Compares the world after a tick with the recorded tick.
fn compare_tick(rec: &UavStates, w: &World, point_mass: bool) -> Option<Difference> {
    let tick = w.tick();
    if rec.tick != tick {
        return Some(Difference {
            tick,
            uav: None,
            field: "tick".into(),
            recorded: rec.tick.to_string(),
            replayed: tick.to_string(),
            blame: None,
        });
    }
    if rec.checked_len() != Some(w.n_uavs()) {
        let recorded = rec.checked_len().map_or("lists of unequal lengths".into(), |n| n.to_string());
        let replayed = w.n_uavs().to_string();
        return Some(Difference { tick, uav: None, field: "n_uavs".into(), recorded, replayed, blame: None });
    }
    for i in 0..w.n_uavs() {
        let r = rec.get(i)?;
        let now = UavRecord::of(w, i, point_mass);
        if let Some((field, recorded, replayed)) = first_field_difference(&r, &now) {
            let (uav, field) = (Some(i as u32), field.into());
            return Some(Difference { tick, uav, field, recorded, replayed, blame: None });
        }
    }
    None
}

/// Re-runs the recorded scenario, seed and controller in process and compares every tick.
pub fn replay(rec: &Recording) -> Result<ReplayReport, RecordError> {
    let meta = rec.scenario()?;
    let scn = meta.scenario().map_err(|e| fmt_err(&rec.path, e))?;
    let variant = meta.variant().map_err(|e| fmt_err(&rec.path, e))?;
    let point_mass = scn.dynamics == columba_world::scenario::Dynamics::PointMass;
    let mut stream = mcap::MessageStream::new(&rec.data).map_err(|e| rec.mcap(e))?;
    let mut next_states = || -> Result<Option<UavStates>, RecordError> {
        for m in stream.by_ref() {
            let m = m.map_err(|e| rec.mcap(e))?;
            if m.channel.topic == TOPIC_UAVS {
                return Ok(Some(rec.parse(&m)?));
            }
        }
        Ok(None)
    };
    // A flight a signal ended is replayed as far as it was recorded.
    let mut recorded_hash = None;
    let (mut interrupted, mut recorded_total) = (false, 0u64);
    let mut control = Vec::new();
    rec.for_each(|m| {
        if m.channel.topic == super::TOPIC_CONTROL {
            let e: super::ControlEvent = rec.parse(m)?;
            control.push(e.to_log_event().map_err(|e| fmt_err(&rec.path, format!("/control: {e}")))?);
        } else if m.channel.topic == TOPIC_SUMMARY {
            let s: SummaryRecord = rec.parse(m)?;
            recorded_hash = Some(s.trajectory_hash).filter(|h| !h.is_empty());
            interrupted = s.interrupted;
        } else if m.channel.topic == TOPIC_UAVS {
            recorded_total += 1;
        }
        Ok(())
    })?;
    let stop = std::sync::atomic::AtomicBool::new(interrupted && recorded_total == 0);
    let (mut matched, mut replayed, mut recorded) = (0u64, 0u64, 0u64);
    let mut first: Option<Difference> = None;
    let mut err = None;
    let losses: Vec<columba_world::compare::Loss> = meta.losses.iter().map(|&l| l.into()).collect();
    // The host's events in tick order (a lost flag before the runs starting at its tick).
    control.sort_by_key(|e| (e.tick(), e.kind()));
    let log = match control.is_empty() {
        true => columba_world::replay::ControlLog::from_losses(&scn, &losses),
        false => columba_world::replay::ControlLog { events: control },
    };
    let summary = columba_world::replay::run_logged(&scn, meta.seed, variant, &log, &stop, |w| {
        replayed += 1;
        if first.is_some() || err.is_some() {
            return;
        }
        match next_states() {
            Ok(Some(r)) => {
                recorded += 1;
                match compare_tick(&r, w, point_mass) {
                    Some(mut d) => {
                        if let Some(u) = d.uav {
                            let related: Vec<u32> = w.neighbours(u as usize).map(|j| j as u32).collect();
                            d.blame = Some(log.blame(d.tick, u, &related));
                        }
                        first = Some(d)
                    }
                    None => matched += 1,
                }
                if interrupted && recorded == recorded_total {
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
            Ok(None) => {
                first = Some(Difference {
                    tick: w.tick(),
                    uav: None,
                    field: "tick".into(),
                    recorded: "(end of recording)".into(),
                    replayed: w.tick().to_string(),
                    blame: None,
                })
            }
            Err(e) => err = Some(e),
        }
    })
    .map_err(|e| fmt_err(&rec.path, e))?;
    if let Some(e) = err {
        return Err(e);
    }
    // Ticks recorded beyond the end of the replay.
    let mut extra = None;
    if first.is_none()
        && let Some(r) = next_states()?
    {
        extra = Some(r.tick);
    }
    if let Some(t) = extra {
        first = Some(Difference {
            tick: t,
            uav: None,
            field: "tick".into(),
            recorded: t.to_string(),
            replayed: "(end of replay)".into(),
            blame: None,
        });
    }
    // Count the rest of the recorded ticks.
    while next_states()?.is_some() {
        recorded += 1;
    }
    recorded += extra.is_some() as u64;
    Ok(ReplayReport {
        identical: first.is_none(),
        recorded_ticks: recorded,
        replayed_ticks: replayed,
        ticks_matched: matched,
        first_difference: first,
        recorded_trajectory_hash: recorded_hash,
        replayed_trajectory_hash: summary.trajectory_hash,
        mode: meta.mode,
        interrupted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use columba_world::world::Variant;

    #[test]
    fn a_recorded_sim_reads_back_and_replays_identically() {
        let dir = std::env::temp_dir().join(format!("columba-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("paper.mcap");
        let mut s = columba_world::scenario::load("paper").unwrap();
        s.mission.t_max = 8.0;
        let (summary, stats) = super::super::record_sim(&path, &s, 5, Variant::Pigeon, "scale", &[], |_| {}).unwrap();
        assert_eq!(stats.ticks, 80);
        let rec = Recording::open(&path).unwrap();
        let info = rec.info().unwrap();
        assert_eq!(info.ticks, 80);
        assert_eq!(info.n_uavs, 10);
        assert_eq!(info.scenario.seed, 5);
        assert_eq!(info.summary.unwrap()["trajectory_hash"], summary.trajectory_hash);
        let r = replay(&rec).unwrap();
        assert!(r.identical, "{:?}", r.first_difference);
        assert_eq!((r.recorded_ticks, r.replayed_ticks, r.ticks_matched), (80, 80, 80));
        assert_eq!(r.replayed_trajectory_hash, summary.trajectory_hash);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_changed_bit_is_the_first_difference() {
        let s = columba_world::scenario::load("paper").unwrap();
        let w = World::new(&s, 1, Variant::Pigeon).unwrap();
        let a = UavRecord::of(&w, 3, false);
        let mut b = a;
        b.position.y = f64::from_bits(b.position.y.to_bits() ^ 1);
        assert_eq!(first_field_difference(&a, &b).unwrap().0, "position.y");
        assert!(first_field_difference(&a, &a).is_none());
    }
}
