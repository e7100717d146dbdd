//! Command-line parsing and dispatch. Every subcommand validates its whole configuration before
//! any work starts and returns an exit code (documented in the README):
//! 0 success (all arrived, no fault), 1 completed with faults or not all arrived,
//! 2 bad input (usage or scenario), 3 runtime failure.
mod agent;
mod bench;
mod compare;
mod inspect;
mod plot;
mod replay;
mod run;
mod scenario;
mod sim;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

pub const EXIT_OK: u8 = 0;
pub const EXIT_INCOMPLETE: u8 = 1;
pub const EXIT_BAD_INPUT: u8 = 2;
pub const EXIT_RUNTIME: u8 = 3;
/// Stopped by SIGINT or SIGTERM (the result so far printed, recordings finished).
pub const EXIT_INTERRUPTED: u8 = 130;

#[derive(Parser)]
#[command(name = "columba", version, about = "Zero-copy shared-memory swarm runtime for pigeon-inspired UAV flocking")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the whole swarm in one process, deterministically.
    Sim(sim::Args),
    /// Run controllers over many seeds and print the comparison table.
    Compare(compare::Args),
    /// Figures (PNG or SVG) from a run directory or a compare directory.
    Plot(plot::Args),
    /// Start a host and its agent processes and fly the scenario over shared memory.
    Run(run::RunArgs),
    /// The host alone (spawns its agents, or waits for agents started by hand).
    Host(run::HostArgs),
    /// One agent process: runs the controllers of its UAVs.
    Agent(agent::Args),
    /// Benchmarks that print figures.
    Bench(bench::Args),
    /// Print what a recording (--record FILE.mcap) holds: scenario, channels, metrics, faults.
    Inspect(inspect::Args),
    /// Re-run a recording's scenario and seed in process and check the trajectory is identical.
    Replay(replay::Args),
    /// Scenario tools: `generate forest|trap --seed S` writes a random, valid scenario.
    Scenario(scenario::Args),
}

/// The longest wait any option asks for (s): a day.
pub const MAX_WAIT_S: f64 = 86_400.0;

/// A wait of `v` seconds given as `flag`: positive and at most [`MAX_WAIT_S`].
pub fn wait_s(flag: &str, v: f64) -> Result<std::time::Duration, Failure> {
    if !(v.is_finite() && v > 0.0 && v <= MAX_WAIT_S) {
        return Err(Failure::bad_input(anyhow::anyhow!("{flag} {v}: must be positive and at most {MAX_WAIT_S} s")));
    }
    Ok(std::time::Duration::from_secs_f64(v))
}

/// A failure with the exit code it maps to.
#[derive(Debug)]
pub struct Failure {
    pub code: u8,
    pub error: anyhow::Error,
}

impl Failure {
    pub fn bad_input(e: impl Into<anyhow::Error>) -> Self {
        Failure { code: EXIT_BAD_INPUT, error: e.into() }
    }
    /// A runtime error; a benchmark stopped by SIGINT/SIGTERM exits 130 like `columba run`.
    pub fn runtime(e: impl Into<anyhow::Error>) -> Self {
        let error = e.into();
        let code = if error.is::<columba_bench::Interrupted>() { 130 } else { EXIT_RUNTIME };
        Failure { code, error }
    }
}

/// Output piped into a reader that stopped (`columba sim --json | head -c 10`) ends the process
/// quietly with 141 (128 + SIGPIPE), as a shell tool killed by SIGPIPE would, instead of a panic.
/// The standard library ignores SIGPIPE (the uds transport needs EPIPE as an error), so a print
/// to a closed stdout panics; the hook turns exactly that panic into the exit.
fn quiet_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let p = info.payload();
        let msg = p.downcast_ref::<String>().map(String::as_str).or_else(|| p.downcast_ref::<&str>().copied());
        if msg.is_some_and(|m| m.starts_with("failed printing to stdout") && m.contains("Broken pipe")) {
            std::process::exit(141);
        }
        default(info)
    }));
}

pub fn main() -> ExitCode {
    quiet_broken_pipe();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_BAD_INPUT } else { EXIT_OK };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = match cli.command {
        Command::Sim(a) => sim::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Run(a) => run::run(a),
        Command::Host(a) => run::host(a),
        Command::Agent(a) => agent::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Scenario(a) => scenario::run(a),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(f) => {
            eprintln!("columba: error: {}", one_clause_each(&f.error));
            ExitCode::from(f.code)
        }
    }
}

/// The controller the agents run.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ControllerArg {
    Pigeon,
    Egalitarian,
    Hierarchical,
    NoTempTargets,
    /// The Olfati-Saber (2006) flocking baseline (algorithm 3).
    OlfatiSaber,
}

impl ControllerArg {
    pub fn variant(self) -> columba_world::Variant {
        use columba_world::Variant;
        match self {
            ControllerArg::Pigeon => Variant::Pigeon,
            ControllerArg::Egalitarian => Variant::Egalitarian,
            ControllerArg::Hierarchical => Variant::Hierarchical,
            ControllerArg::NoTempTargets => Variant::NoTempTargets,
            ControllerArg::OlfatiSaber => Variant::OlfatiSaber,
        }
    }
}

/// The rule set: the paper's [SPEC] model or every [SCALE] rule on.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum RulesArg {
    Spec,
    Scale,
}

impl RulesArg {
    pub fn rules(self) -> columba_world::compare::Rules {
        match self {
            RulesArg::Spec => columba_world::compare::Rules::Spec,
            RulesArg::Scale => columba_world::compare::Rules::Scale,
        }
    }
}

/// Scenario selection shared by the subcommands that fly one.
#[derive(clap::Args, Clone, Debug)]
pub struct ScenarioArgs {
    /// Built-in scenario name or path to a scenario TOML file.
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// [SCALE] rules on (`scale`, the default) or the plain [SPEC] model (`spec`).
    #[arg(long, value_enum, default_value = "scale")]
    pub rules: RulesArg,
}

impl ScenarioArgs {
    /// Loads and validates the scenario with the rule set applied.
    pub fn load(&self) -> Result<columba_world::Scenario, Failure> {
        let s = columba_world::scenario::load(&self.scenario).map_err(Failure::bad_input)?;
        Ok(self.rules.rules().apply(&s))
    }
}

/// `--with` / `--without`: single rules turned on or off on top of the rule set.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct RuleToggles {
    /// Turn these [SCALE] rules off (comma-separated names, e.g. `target_turn`), for ablations;
    /// a compare table's `rules` column then reads `scale-without-NAME`.
    #[arg(long, value_delimiter = ',', value_name = "RULE")]
    pub without: Vec<String>,
    /// Turn these rules on with their default values where the scenario has them off
    /// (comma-separated names: `safety`); a compare table's `rules` column then reads
    /// `scale-with-NAME`.
    #[arg(long, value_delimiter = ',', value_name = "RULE")]
    pub with: Vec<String>,
}

impl RuleToggles {
    /// Applies the toggles to `scn`; an unknown name is bad input.
    pub fn apply(&self, scn: &mut columba_world::Scenario) -> Result<(), Failure> {
        for name in &self.without {
            scn.rule_off(name).map_err(|e| Failure::bad_input(anyhow::anyhow!("--without: {e}")))?;
        }
        for name in &self.with {
            scn.rule_on(name).map_err(|e| Failure::bad_input(anyhow::anyhow!("--with: {e}")))?;
        }
        Ok(())
    }
}

/// A progress bar on stderr of `len` steps, only when stderr is a terminal and not `--json`.
pub fn progress(len: u64, json: bool, what: &str) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if json || !std::io::stderr().is_terminal() {
        return None;
    }
    let pb = indicatif::ProgressBar::new(len);
    let style = indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {elapsed_precise} (eta {eta})")
        .map(|s| s.progress_chars("=> "))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_message(what.to_string());
    Some(pb)
}

/// Ticks of a scenario's time limit (the length of a run's progress bar).
pub fn ticks_of(s: &columba_world::Scenario) -> u64 {
    (s.mission.t_max / s.params.dt_ctrl).round().max(1.0) as u64
}

/// The recorder of `--record FILE` and `--live ADDR` (none without either); says where the live
/// view is.
pub fn recorder(
    file: Option<&std::path::Path>,
    live: Option<std::net::SocketAddr>,
    scenario: &columba_world::Scenario,
    meta: columba_record::ScenarioRecord,
) -> Result<Option<columba_record::Recorder>, Failure> {
    let out = columba_record::Outputs { file: file.map(|p| p.to_path_buf()), live };
    if out.is_empty() {
        return Ok(None);
    }
    let r = columba_record::Recorder::start(&out, scenario, meta).map_err(Failure::bad_input)?;
    if let Some(addr) = r.live_addr() {
        eprintln!("columba: live on ws://{addr} (Foxglove: Open connection, Foxglove WebSocket)");
    }
    Ok(Some(r))
}

/// What `sim` and `run` do with every tick: record it (`--record`), move the progress bar and
/// write the CSV trace (`--out`). The first write error is kept and reported by [`TickSinks::close`].
pub struct TickSinks {
    pub recorder: Option<columba_record::Recorder>,
    bar: Option<indicatif::ProgressBar>,
    trace: Option<columba_world::sim::CsvTrace<std::io::BufWriter<std::fs::File>>>,
    io_err: Option<std::io::Error>,
}

impl TickSinks {
    /// `trace_dir`: the `--out` directory (it must exist) for `trajectory.csv`.
    pub fn new(
        scenario: &columba_world::Scenario,
        json: bool,
        trace_dir: Option<&std::path::Path>,
        recorder: Option<columba_record::Recorder>,
    ) -> Result<TickSinks, Failure> {
        let trace = match trace_dir {
            Some(dir) => {
                let f = std::fs::File::create(dir.join("trajectory.csv")).map_err(Failure::runtime)?;
                Some(columba_world::sim::CsvTrace::new(std::io::BufWriter::new(f)).map_err(Failure::runtime)?)
            }
            None => None,
        };
        let bar = progress(ticks_of(scenario), json, &scenario.name);
        Ok(TickSinks { recorder, bar, trace, io_err: None })
    }

    pub fn on_tick(&mut self, w: &columba_world::World) {
        if let Some(r) = self.recorder.as_mut() {
            r.on_tick(w);
        }
        if let Some(b) = &self.bar {
            b.set_position(w.tick());
        }
        if let Some(t) = self.trace.as_mut()
            && let Err(e) = t.write(w)
        {
            self.io_err.get_or_insert(e);
        }
    }

    /// Clears the bar, flushes the trace and ends the recording with `end()` (its summary): the
    /// first error of any of them, which the caller reports after it printed the flight's result,
    /// so a full disk never loses the result. Every sink is closed whatever the others did.
    pub fn close(self, end: impl FnOnce() -> anyhow::Result<columba_record::Finish>) -> Option<Failure> {
        if let Some(b) = self.bar {
            b.finish_and_clear();
        }
        let mut first: Option<anyhow::Error> =
            self.io_err.map(|e| anyhow::Error::new(e).context("--out trajectory.csv"));
        if let Some(t) = self.trace
            && let Err(e) = t.finish()
        {
            first.get_or_insert(anyhow::Error::new(e).context("--out trajectory.csv"));
        }
        if let Some(r) = self.recorder
            && let Err(e) = end().and_then(|f| r.finish(f).map_err(anyhow::Error::new))
        {
            first.get_or_insert(e.context("--record"));
        }
        first.map(Failure::runtime)
    }
}

/// An error and its causes, each clause once: a cause whose text its context already holds
/// (an I/O error a message quotes) is not repeated.
pub fn one_clause_each(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for c in e.chain() {
        let s = c.to_string();
        if out.contains(&s) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&s);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error whose message quotes its source, as many library errors do.
    #[derive(Debug)]
    struct Quoting(std::io::Error);
    impl std::fmt::Display for Quoting {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "opening x: {}", self.0)
        }
    }
    impl std::error::Error for Quoting {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn every_clause_of_an_error_is_printed_once() {
        let io = || std::io::Error::from(std::io::ErrorKind::NotFound);
        let e = anyhow::Error::new(Quoting(io())).context("--scenario s.toml");
        let text = one_clause_each(&e);
        assert_eq!(text, format!("--scenario s.toml: opening x: {}", io()));
        // Causes that add something are all kept.
        let e = anyhow::Error::new(io()).context("reading").context("--record f");
        assert_eq!(one_clause_each(&e), format!("--record f: reading: {}", io()));
    }
}
