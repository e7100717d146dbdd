//! `columba bench`: transports side by side against the machine floor, in one run. Sweeps
//! transport × wait strategy × N × packing with warm-up and a fixed number of ticks; reports
//! throughput, latency, CPU per tick and memory, and the ratios that say what distribution costs.
use crate::pingpong::{OneWay, iceoryx2_pingpong_until, pipe_pingpong_until};
use columba_host::Transport;
use columba_transport::Wait;
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cores: usize,
    pub model: String,
    pub kernel: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Floor {
    pub iceoryx2_spin_one_way: OneWay,
    pub iceoryx2_block_one_way: OneWay,
    /// A raw Zenoh put ping-pong over loopback TCP, blocking (`pingpong::zenoh_pingpong_until`).
    pub zenoh_block_one_way: OneWay,
    pub pipe_same_core_one_way: OneWay,
    pub pipe_cross_core_one_way: OneWay,
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub transport: String,
    pub wait: String,
    /// How agents were woken: `gate`, `events` (iceoryx2), `socket` (uds), `channel` (inproc).
    pub wake: String,
    pub n: usize,
    pub uavs_per_agent: usize,
    pub agents: usize,
    /// Timed ticks of the reported repeat (after the warm-up).
    pub ticks: u64,
    /// Repeats run; the row is the one with the median ticks/s.
    pub repeats: usize,
    pub ticks_per_s: f64,
    pub uav_updates_per_s: f64,
    pub tick_p50_us: f64,
    pub tick_p99_us: f64,
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
    /// CPU time of host and agents (user + system) per tick.
    pub cpu_us_per_tick: f64,
    pub host_rss_mb: f64,
    /// Median resident memory of the agent processes (0 for in-process agents).
    pub agent_rss_mb: f64,
    /// Set when a repeat hit the wall-time budget of a row and was cut short.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// A configuration of the sweep that was not run, and why.
#[derive(Debug, Clone, Serialize)]
pub struct Skipped {
    pub transport: String,
    pub wait: String,
    pub n: usize,
    pub uavs_per_agent: usize,
    pub reason: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub machine: Machine,
    pub floor: Floor,
    pub results: Vec<Row>,
    pub skipped: Vec<Skipped>,
    pub ratios: Vec<Ratio>,
}

/// One target ratio, measured in this run.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    pub what: String,
    pub value: f64,
    pub target: String,
    pub met: bool,
}

/// One configuration of the sweep.
#[derive(Debug, Clone, Copy)]
pub struct Config {
    pub transport: Transport,
    pub wait: Wait,
    pub n: usize,
    pub k: usize,
}

/// Where the Zenoh rows and the raw Zenoh ping-pong run: the host's address (default loopback)
/// and a command the agents and the ping-pong peer run under (`ip netns exec NS`: the other end
/// of a veth pair, a second machine as far as the network goes).
#[derive(Debug, Clone, Default)]
pub struct ZenohNet {
    pub listen_ip: Option<String>,
    pub launcher: Vec<String>,
}

impl ZenohNet {
    /// A `tcp/IP:PORT` endpoint with a port free on the host's address now.
    pub fn endpoint(&self) -> anyhow::Result<String> {
        match &self.listen_ip {
            None => columba_transport::zenoh::free_loopback_endpoint(),
            Some(ip) => {
                let addr: std::net::IpAddr = ip.parse().map_err(|_| anyhow::anyhow!("{ip}: not an IP address"))?;
                let port = std::net::TcpListener::bind((addr, 0))?.local_addr()?.port();
                Ok(match addr {
                    std::net::IpAddr::V4(_) => format!("tcp/{addr}:{port}"),
                    std::net::IpAddr::V6(_) => format!("tcp/[{addr}]:{port}"),
                })
            }
        }
    }

    /// `exe` under the launcher.
    pub fn command(&self, exe: &std::path::Path) -> std::process::Command {
        columba_host::supervisor::launched(&self.launcher, exe)
    }
}

pub fn machine() -> Machine {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default().trim().to_string();
    Machine { cores: std::thread::available_parallelism().map_or(1, |n| n.get()), model, kernel }
}

/// Wall time of one floor ping-pong at most (a busy machine can make 5000 spinning round trips
/// take minutes); `OneWay::round_trips` says how many were made.
pub const FLOOR_BUDGET: Duration = Duration::from_secs(15);

/// The floor; stops early (with an error) when `stop` is set (SIGINT/SIGTERM).
pub fn floor(exe: &std::path::Path, round_trips: usize, stop: &AtomicBool, net: &ZenohNet) -> anyhow::Result<Floor> {
    let b = Some(FLOOR_BUDGET);
    let (c0, c1) = crate::pingpong::floor_cores();
    Ok(Floor {
        iceoryx2_spin_one_way: iceoryx2_pingpong_until(exe, true, round_trips, Some((c0, c1)), stop, b)?,
        iceoryx2_block_one_way: iceoryx2_pingpong_until(exe, false, round_trips, None, stop, b)?,
        zenoh_block_one_way: crate::pingpong::zenoh_pingpong_until(exe, round_trips / 2, stop, b, net)?,
        pipe_same_core_one_way: pipe_pingpong_until(round_trips, (c0, c0), stop, b)?,
        pipe_cross_core_one_way: pipe_pingpong_until(round_trips, (c0, c1), stop, b)?,
    })
}

/// Spinning processes (agents and the host) beyond this many per core only starve each other:
/// each spinner holds its core until it yields, and a tick needs every one of them to run.
pub const SPINNERS_PER_CORE: usize = 6;

/// The configurations of the full sweep, or of `--quick`, and those skipped with the reason.
pub fn configs(quick: bool, cores: usize) -> (Vec<Config>, Vec<Skipped>) {
    let transports = [Transport::Iceoryx2, Transport::Uds, Transport::Inproc];
    let waits = [Wait::Block, Wait::Spin, Wait::Hybrid { spin_us: 50 }];
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    if quick {
        for t in [Transport::Iceoryx2, Transport::Uds, Transport::Inproc] {
            out.push(Config { transport: t, wait: Wait::Block, n: 50, k: 1 });
        }
        for t in [Transport::Iceoryx2, Transport::Uds] {
            out.push(Config { transport: t, wait: Wait::Spin, n: 1, k: 1 });
        }
        out.push(Config { transport: Transport::Zenoh, wait: Wait::Block, n: 10, k: 1 });
        return (out, skipped);
    }
    for t in transports {
        for w in waits {
            let sizes = [1usize, 10, 50, 100, 200].map(|n| (n, 1)).into_iter().chain([(1000, 50)]);
            for (n, k) in sizes {
                let spinners = n.div_ceil(k) + 1;
                if w == Wait::Spin && spinners > SPINNERS_PER_CORE * cores {
                    skipped.push(Skipped {
                        transport: t.name().into(),
                        wait: w.name().into(),
                        n,
                        uavs_per_agent: k,
                        reason: format!(
                            "{spinners} spinning agents and host on {cores} cores ({:.0}x oversubscribed, limit \
                             {SPINNERS_PER_CORE}x): spinners only starve each other; see the hybrid row",
                            spinners as f64 / cores as f64
                        ),
                    });
                    continue;
                }
                out.push(Config { transport: t, wait: w, n, k });
            }
        }
    }
    // Zenoh: the round trip of one UAV, blocking and spinning, the ticks of 10 and 100 UAVs and
    // of 1000 packed 50 to an agent.
    for (w, n, k) in
        [(Wait::Block, 1, 1), (Wait::Spin, 1, 1), (Wait::Block, 10, 1), (Wait::Block, 100, 1), (Wait::Block, 1000, 50)]
    {
        out.push(Config { transport: Transport::Zenoh, wait: w, n, k });
    }
    (out, skipped)
}

/// Timed ticks for a row of `n` UAVs: `base`, fewer for large swarms (at most `uav_ticks` UAV
/// updates per repeat), never under 50.
pub fn ticks_for(n: usize, base: u64, uav_ticks: u64) -> u64 {
    (uav_ticks / n.max(1) as u64).clamp(50.min(base), base.max(1))
}

/// Resident memory of a process (MB; 0 when /proc will not say).
pub(crate) fn rss_mb(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// CPU time (user + system, s) of a process from /proc (all its threads).
fn proc_cpu_s(pid: u32) -> f64 {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { return 0.0 };
    let Some(rest) = stat.rsplit(") ").next() else { return 0.0 };
    let f: Vec<&str> = rest.split(' ').collect();
    // Fields 14 and 15 (utime, stime) are 11 and 12 after the state.
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    (ticks(11) + ticks(12)) / hz
}

/// CPU of this process (host and in-process agent threads) and of the agent processes.
fn cpu_of(pids: &[u32]) -> f64 {
    // SAFETY: getrusage into a zeroed struct we own.
    let mut r: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut r) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(r.ru_utime) + tv(r.ru_stime) + pids.iter().map(|&p| proc_cpu_s(p)).sum::<f64>()
}

/// Budgets of one row.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    pub warmup: u64,
    pub ticks: u64,
    /// A repeat still running after this is stopped and reported with the ticks it made.
    pub wall: std::time::Duration,
}

/// Runs one repeat of a configuration; `stop` (SIGINT/SIGTERM) ends it early, and so does the
/// wall budget. Errors when interrupted by `stop`.
pub fn measure_once(
    exe: &std::path::Path,
    c: Config,
    b: Budget,
    stop: &Arc<AtomicBool>,
    net: &ZenohNet,
) -> anyhow::Result<Row> {
    let end = b.warmup + b.ticks;
    let mut scn = crate::scaled::scaled_swarm(c.n, end + 1)?;
    // Half a tick of slack, so that the tick that ends the measurement always runs.
    scn.mission.t_max = (end as f64 + 0.5) * scn.params.dt_ctrl;
    let mut cfg = crate::lockstep_config(scn, exe, c.transport, columba_host::Wake::Gate, c.wait, c.k, b.warmup);
    if c.transport == Transport::Zenoh {
        cfg.zenoh.endpoint = net.endpoint()?;
        cfg.zenoh_launcher = net.launcher.clone();
    }
    // The host stops on this flag: set by `stop` or when the wall budget is spent.
    let row_stop = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let cut = Arc::new(AtomicBool::new(false));
    // The wall budget counts from the first tick: starting hundreds of agents on a busy machine
    // is bounded by the host's ready timeout instead.
    let t_ref = Instant::now();
    let first_tick_ms = Arc::new(AtomicU64::new(u64::MAX));
    let watcher = {
        let (row_stop, done, cut, stop) = (row_stop.clone(), done.clone(), cut.clone(), stop.clone());
        let first = first_tick_ms.clone();
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                if stop.load(Ordering::Relaxed) {
                    row_stop.store(true, Ordering::Relaxed);
                    return;
                }
                let f = first.load(Ordering::Relaxed);
                if f != u64::MAX && t_ref.elapsed() >= Duration::from_millis(f) + b.wall {
                    cut.store(true, Ordering::Relaxed);
                    row_stop.store(true, Ordering::Relaxed);
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        })
    };
    let needle = cfg.space.run_id.clone();
    let mut pids: Vec<u32> = Vec::new();
    let (mut cpu0, mut cpu1, mut t_end) = (0.0, None, end);
    let (mut host_rss, mut agent_rss) = (0.0, 0.0);
    let result = columba_host::run(&cfg, row_stop.clone(), |w| {
        let t = w.tick();
        if t == 1 {
            first_tick_ms.store(t_ref.elapsed().as_millis() as u64, Ordering::Relaxed);
        }
        if t == b.warmup {
            pids = crate::soak::processes_mentioning(&needle);
            cpu0 = cpu_of(&pids);
        }
        let last = t == end || (cut.load(Ordering::Relaxed) && cpu1.is_none() && t > b.warmup);
        if last && cpu1.is_none() {
            cpu1 = Some(cpu_of(&pids));
            t_end = t;
            host_rss = rss_mb(std::process::id());
            let mut v: Vec<f64> = pids.iter().map(|&p| rss_mb(p)).filter(|&m| m > 0.0).collect();
            v.sort_by(f64::total_cmp);
            agent_rss = v.get(v.len() / 2).copied().unwrap_or(0.0);
        }
    });
    done.store(true, Ordering::Relaxed);
    let _ = watcher.join();
    let r = result?;
    if stop.load(Ordering::Relaxed) {
        anyhow::bail!("interrupted");
    }
    let timed = t_end.saturating_sub(b.warmup).max(1);
    let cut = cut.load(Ordering::Relaxed);
    Ok(Row {
        transport: c.transport.name().into(),
        wait: c.wait.name().into(),
        wake: r.wake.clone(),
        n: c.n,
        uavs_per_agent: c.k,
        agents: r.agents.len(),
        ticks: timed,
        repeats: 1,
        ticks_per_s: r.ticks_per_s,
        uav_updates_per_s: r.ticks_per_s * c.n as f64,
        tick_p50_us: r.latency.tick.p50_us,
        tick_p99_us: r.latency.tick.p99_us,
        round_trip_p50_us: r.latency.round_trip.p50_us,
        round_trip_p99_us: r.latency.round_trip.p99_us,
        cpu_us_per_tick: cpu1.map_or(0.0, |c1| (c1 - cpu0) * 1e6 / timed as f64),
        host_rss_mb: host_rss,
        agent_rss_mb: agent_rss,
        note: cut.then(|| format!("cut at the {:.0} s budget after {timed} ticks", b.wall.as_secs_f64())),
    })
}

/// A configuration whose first repeat (start, ticks and stop) took longer than this is not
/// repeated.
pub const SLOW_REPEAT: Duration = Duration::from_secs(20);

/// Runs `repeats` repeats of a configuration and returns the one with the median ticks/s.
pub fn measure(
    exe: &std::path::Path,
    c: Config,
    b: Budget,
    repeats: usize,
    stop: &Arc<AtomicBool>,
    net: &ZenohNet,
) -> anyhow::Result<Row> {
    let mut rows = Vec::with_capacity(repeats);
    for k in 0..repeats.max(1) {
        let t0 = Instant::now();
        let row = measure_once(exe, c, b, stop, net)?;
        let cut = row.note.is_some();
        rows.push(row);
        // A row over its budget once will be over it again, and one whose first repeat took
        // longer than SLOW_REPEAT (starting hundreds of processes on a busy machine): one
        // repeat is all it gets (`repeats` says so).
        if k == 0 && (cut || t0.elapsed() > SLOW_REPEAT) {
            break;
        }
    }
    rows.sort_by(|a, b| a.ticks_per_s.total_cmp(&b.ticks_per_s));
    let n = rows.len();
    let mut row = rows.swap_remove(n / 2);
    row.repeats = n;
    Ok(row)
}

/// The target ratios of the benchmark issue, from this run's rows and floor.
pub fn ratios(rows: &[Row], f: &Floor, cores: usize) -> Vec<Ratio> {
    let find = |t: &str, w: &str, n: usize| {
        rows.iter().find(|r| r.transport == t && r.wait == w && r.n == n && r.uavs_per_agent == 1)
    };
    let mut out = Vec::new();
    if let Some(r) = find("iceoryx2", "spin", 1) {
        let v = r.round_trip_p50_us / (2.0 * f.iceoryx2_spin_one_way.p50_us);
        out.push(Ratio {
            what: "iceoryx2 spinning round trip (N=1) / raw iceoryx2 spinning ping-pong round trip".into(),
            value: v,
            target: "<= 2".into(),
            met: v <= 2.0,
        });
    }
    for (n, w, target) in [(50, "block", 1.5), (100, "block", 1.5), (1, "spin", 5.0)] {
        if let (Some(a), Some(b)) = (find("iceoryx2", w, n), find("uds", w, n)) {
            let v = a.ticks_per_s / b.ticks_per_s;
            out.push(Ratio {
                what: format!("iceoryx2 / uds ticks/s at N={n}, {w}"),
                value: v,
                target: format!(">= {target}"),
                met: v >= target,
            });
        }
    }
    // Every Zenoh row: its UAVs' round trip and its tick against the raw Zenoh round trip.
    let raw_zenoh_rtt = 2.0 * f.zenoh_block_one_way.p50_us;
    for r in rows.iter().filter(|r| r.transport == "zenoh") {
        let row = format!("{} N={} K={}", r.wait, r.n, r.uavs_per_agent);
        out.push(Ratio {
            what: format!("zenoh {row}: round trip / raw Zenoh blocking ping-pong round trip"),
            value: r.round_trip_p50_us / raw_zenoh_rtt,
            target: "-".into(),
            met: true,
        });
        if r.n > 1 {
            out.push(Ratio {
                what: format!("zenoh {row}: tick / raw Zenoh blocking ping-pong round trip"),
                value: r.tick_p50_us / raw_zenoh_rtt,
                target: "-".into(),
                met: true,
            });
        }
    }
    if let Some(r) = find("iceoryx2", "block", 100) {
        let per_uav = r.tick_p50_us * cores as f64 / 100.0;
        let pipe_rtt = 2.0 * f.pipe_same_core_one_way.p50_us;
        let v = per_uav / pipe_rtt;
        out.push(Ratio {
            what: "per-UAV cost at N=100 (tick p50 x cores / N) / same-core pipe round trip".into(),
            value: v,
            target: "<= 1.5".into(),
            met: v <= 1.5,
        });
    }
    // The target is for an agent of one UAV on this machine; a packed agent maps the services of
    // all its UAVs, and a Zenoh agent carries a session with its runtime: both are reported
    // beside it, without a target.
    let rss = |packed: bool| {
        rows.iter()
            .filter(|r| !["inproc", "zenoh"].contains(&r.transport.as_str()) && (r.uavs_per_agent > 1) == packed)
            .map(|r| r.agent_rss_mb)
            .reduce(f64::max)
    };
    if let Some(r) = rows.iter().filter(|r| r.transport == "zenoh").map(|r| r.agent_rss_mb).reduce(f64::max) {
        out.push(Ratio { what: "largest zenoh agent RSS (MB)".into(), value: r, target: "-".into(), met: true });
    }
    if let Some(r) = rss(true) {
        out.push(Ratio { what: "largest packed agent RSS (MB)".into(), value: r, target: "-".into(), met: true });
    }
    if let Some(r) = rss(false) {
        out.push(Ratio {
            what: "largest one-UAV agent RSS (MB)".into(),
            value: r,
            target: "< 10".into(),
            met: r < 10.0,
        });
    }
    out
}

/// Writes the per-N plot of ticks/s per transport (blocking waits, one UAV per agent) as SVG.
pub fn plot_svg(rows: &[Row], path: &std::path::Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    columba_plot::ensure_font()?;
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let ns = [1usize, 10, 50, 100, 200];
    let ymax = rows.iter().map(|r| r.ticks_per_s).fold(1.0, f64::max) * 2.0;
    let mut chart = ChartBuilder::on(&root)
        .caption("lockstep ticks/s by transport (blocking waits, one UAV per agent)", ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((1f64..250f64).log_scale(), (1f64..ymax).log_scale())?;
    chart.configure_mesh().x_desc("N (UAVs = agent processes)").y_desc("ticks/s").draw()?;
    for (t, color) in [("iceoryx2", &BLUE), ("uds", &RED), ("inproc", &GREEN)] {
        let pts: Vec<(f64, f64)> = ns
            .iter()
            .filter_map(|&n| {
                rows.iter().find(|r| r.transport == t && r.wait == "block" && r.n == n && r.uavs_per_agent == 1)
            })
            .map(|r| (r.n as f64, r.ticks_per_s))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color))?
            .label(t)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))?;
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw()?;
    root.present()?;
    Ok(())
}
