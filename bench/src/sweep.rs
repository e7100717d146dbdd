//! `columba bench`: transports side by side against the machine floor, in one run. Sweeps
//! transport × wait strategy × N × packing with warm-up and a fixed number of ticks; reports
//! throughput, latency, CPU per tick and memory, and the ratios that say what distribution costs.
use crate::pingpong::{OneWay, iceoryx2_pingpong, pipe_pingpong};
use columba_core::ipc::Wait;
use columba_host::Transport;
use serde::Serialize;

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
    pub pipe_same_core_one_way: OneWay,
    pub pipe_cross_core_one_way: OneWay,
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub transport: String,
    pub wait: String,
    pub n: usize,
    pub uavs_per_agent: usize,
    pub agents: usize,
    pub ticks: u64,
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
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub machine: Machine,
    pub floor: Floor,
    pub results: Vec<Row>,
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

pub fn floor(exe: &std::path::Path, round_trips: usize) -> anyhow::Result<Floor> {
    Ok(Floor {
        iceoryx2_spin_one_way: iceoryx2_pingpong(exe, true, round_trips, Some((0, 1)))?,
        iceoryx2_block_one_way: iceoryx2_pingpong(exe, false, round_trips, None)?,
        pipe_same_core_one_way: pipe_pingpong(round_trips, (0, 0))?,
        pipe_cross_core_one_way: pipe_pingpong(round_trips, (0, 1))?,
    })
}

/// The configurations of the full sweep, or of `--quick`.
pub fn configs(quick: bool) -> Vec<Config> {
    let transports = [Transport::Iceoryx2, Transport::Uds, Transport::Inproc];
    let waits = [Wait::Block, Wait::Spin, Wait::Hybrid { spin_us: 50 }];
    let mut out = Vec::new();
    if quick {
        for t in [Transport::Iceoryx2, Transport::Uds, Transport::Inproc] {
            out.push(Config { transport: t, wait: Wait::Block, n: 50, k: 1 });
        }
        for t in [Transport::Iceoryx2, Transport::Uds] {
            out.push(Config { transport: t, wait: Wait::Spin, n: 1, k: 1 });
        }
        return out;
    }
    for t in transports {
        for w in waits {
            for n in [1, 10, 50, 100, 200] {
                // Spinning needs a core per spinner: beyond the cores, spinning agents only
                // starve each other (measured; see BENCHMARKS.md), so the sweep stops at 10.
                if w == Wait::Spin && n > 10 && t != Transport::Inproc {
                    continue;
                }
                out.push(Config { transport: t, wait: w, n, k: 1 });
            }
            out.push(Config { transport: t, wait: w, n: 1000, k: 50 });
        }
    }
    out
}

fn cpu_s() -> f64 {
    let mut total = 0.0;
    for who in [libc::RUSAGE_SELF, libc::RUSAGE_CHILDREN] {
        // SAFETY: getrusage into a zeroed struct we own.
        let mut r: libc::rusage = unsafe { std::mem::zeroed() };
        unsafe { libc::getrusage(who, &mut r) };
        let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        total += tv(r.ru_utime) + tv(r.ru_stime);
    }
    total
}

fn rss_mb(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Runs one configuration.
pub fn measure(exe: &std::path::Path, c: Config, warmup: u64, ticks: u64) -> anyhow::Result<Row> {
    let cpu0 = cpu_s();
    let mut host_rss = 0.0;
    let mut agent_rss = 0.0;
    let last = warmup + ticks - 1;
    let (row, report) = crate::runtime::measure_with(exe, c.transport, c.n, c.k, c.wait, warmup, ticks, |w, pids| {
        if w.tick() == last {
            host_rss = rss_mb(std::process::id());
            let mut v: Vec<f64> = pids.iter().map(|&p| rss_mb(p)).filter(|&m| m > 0.0).collect();
            v.sort_by(f64::total_cmp);
            agent_rss = v.get(v.len() / 2).copied().unwrap_or(0.0);
        }
    })?;
    let cpu = cpu_s() - cpu0;
    Ok(Row {
        transport: c.transport.name().into(),
        wait: c.wait.name().into(),
        n: c.n,
        uavs_per_agent: c.k,
        agents: report.agents.len(),
        ticks,
        ticks_per_s: row.ticks_per_s,
        uav_updates_per_s: row.uav_updates_per_s,
        tick_p50_us: row.tick_p50_us,
        tick_p99_us: row.tick_p99_us,
        round_trip_p50_us: row.round_trip_p50_us,
        round_trip_p99_us: row.round_trip_p99_us,
        cpu_us_per_tick: cpu * 1e6 / (warmup + ticks) as f64,
        host_rss_mb: host_rss,
        agent_rss_mb: agent_rss,
    })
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
    if let Some(r) = rows.iter().filter(|r| r.transport != "inproc").map(|r| r.agent_rss_mb).reduce(f64::max) {
        out.push(Ratio { what: "largest agent RSS (MB)".into(), value: r, target: "< 10".into(), met: r < 10.0 });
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
