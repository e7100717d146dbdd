//! `columba-world`: what the host owns and how a tick runs it, with no transport, recording or
//! OS dependency.
//!
//! - [`World`]: world time, the UAV dynamics (docs/model.md §§1, 5), obstacles, the
//!   communication model, neighbourhoods, metrics (§9) and the trajectory hash.
//! - [`scenario`]: scenario files (TOML), validation, the built-in scenarios and seeded starts.
//! - [`tick`]: one control tick, written once, on one thread or several ([`pool`]).
//! - [`sim`]: the in-process simulator (`columba sim`), the same code as host + agents.
//! - [`compare`]: controllers over seeds (`columba compare`).
//! - [`replay`]: a distributed run's control log, and its exact replay in process.
pub mod compare;
pub mod pool;
pub mod replay;
pub mod scenario;
pub mod sim;
pub mod tick;
pub mod world;

pub use scenario::Scenario;
pub use world::*;
