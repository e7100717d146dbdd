//! Misbehaving agents: test doubles, one per failure mode, that prove the host detects, reports
//! and survives it (`columba agent --misbehave KIND`, hidden; the host passes it with
//! `--misbehave AGENT:KIND`). Each variant says what it proves. They exist only in a build with
//! the `test-doubles` feature (the tests turn it on): elsewhere no kind parses and every check
//! of [`is`] is a constant `false`, so the production agent carries none of them.
use std::str::FromStr;

/// Whether this build has the test doubles.
pub const BUILT_IN: bool = cfg!(feature = "test-doubles");

/// Whether `m` is the misbehaviour `kind` (always false without the `test-doubles` feature).
#[inline(always)]
pub fn is(m: Option<Misbehave>, kind: Misbehave) -> bool {
    BUILT_IN && m == Some(kind)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Misbehave {
    /// Exits with status 1 before its hello: proves a crash at start is detected (process exit)
    /// and the run goes on without it, or restarts it by policy.
    CrashAtStart,
    /// Answers the first tick, then stops answering while staying alive: proves the deadline
    /// path (the process and its node are alive, only the tick deadline can tell).
    HangAfterFirstTick,
    /// Sleeps past the tick deadline before every answer: proves late commands are detected
    /// (deadline) and rejected as late, never applied to a later lockstep tick.
    Late,
    /// Sends NaN setpoints: proves non-finite commands are rejected and the agent is marked
    /// faulty after repeated ones.
    Nan,
    /// Commands twice its type's maximum speed: proves the limits of the UAV type are enforced.
    OutOfLimits,
    /// Answers with a tick five ahead of the view's: proves commands for the wrong tick are
    /// rejected and repeated ones make the agent faulty.
    WrongTick,
    /// Also tries to publish on the next UAV's command service: proves the service refuses a
    /// second publisher (or the host rejects the foreign publisher), so that UAV is unaffected.
    OtherUavService,
    /// Ignores SIGTERM and the host's stop: proves the host escalates to SIGKILL and leaves no
    /// process behind.
    IgnoreSigterm,
    /// An impostor (started by hand, not by the host): creates its node, named like the agent's,
    /// and SIGKILLs itself, leaving a dead node: proves the host does not take that for the
    /// agent's death (iceoryx2).
    DieAfterNode,
    /// A squatter (started by hand): retries its ports until another process frees them, then
    /// holds them: proves a restart that finds its ports taken says so and is retried (iceoryx2).
    Squat,
    /// Names its node `columba-odd-A` instead of `columba-agent-A` (started by hand): proves the
    /// host watches the node that said the hello, whatever its name (iceoryx2).
    OddNodeName,
}

impl FromStr for Misbehave {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if !BUILT_IN {
            return Err(format!(
                "misbehaviour `{s}`: the test doubles are not built into this binary (build it with `--features test-doubles`)"
            ));
        }
        Ok(match s {
            "crash-at-start" => Misbehave::CrashAtStart,
            "hang-after-first-tick" => Misbehave::HangAfterFirstTick,
            "late" => Misbehave::Late,
            "nan" => Misbehave::Nan,
            "out-of-limits" => Misbehave::OutOfLimits,
            "wrong-tick" => Misbehave::WrongTick,
            "other-uav-service" => Misbehave::OtherUavService,
            "ignore-sigterm" => Misbehave::IgnoreSigterm,
            "die-after-node" => Misbehave::DieAfterNode,
            "squat" => Misbehave::Squat,
            "odd-node-name" => Misbehave::OddNodeName,
            _ => {
                return Err(format!(
                    "unknown misbehaviour `{s}` (crash-at-start, hang-after-first-tick, late, nan, out-of-limits, \
                     wrong-tick, other-uav-service, ignore-sigterm, die-after-node, squat, odd-node-name)"
                ));
            }
        })
    }
}

/// What the hung test doubles do: nothing, forever. An agent process is SIGKILLed out of it; an
/// in-process agent (a thread cannot be killed from outside) unwinds out of it when the host
/// throws its kill switch, which ends the thread.
pub fn hang() -> ! {
    loop {
        if crate::inproc::agent::killed() {
            std::panic::resume_unwind(Box::new(crate::inproc::agent::Killed));
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// The misbehaviours that act before the agent's hello, for the transports whose agents are
/// processes: `crash-at-start` exits with status 1, `ignore-sigterm` ignores SIGTERM.
pub fn at_process_start(m: Option<Misbehave>) {
    if is(m, Misbehave::CrashAtStart) {
        std::process::exit(1);
    }
    if is(m, Misbehave::IgnoreSigterm) {
        columba_os::ignore_sigterm();
    }
}
