//! `columba-core`: everything that is the same on the host side and the agent side.
//!
//! - [`model`]: the pigeon controller of MODEL.md §§2–4 and 6, a pure function of one UAV's view.
//! - [`world`]: what the host owns: UAV dynamics (§§1, 5), obstacles, neighbour search, metrics.
//! - [`scenario`]: scenario files (TOML), validation and the built-in scenarios.
//! - [`wire`]: the `#[repr(C)]` view and command payloads exchanged with agents.
//! - [`sim`]: the in-process simulator (`columba sim`), which runs the same code as host + agents.
pub mod compare;
pub mod frame;
pub mod gate;
pub mod geometry;
pub mod ipc;
pub mod math;
pub mod model;
pub mod record;
pub mod scenario;
pub mod sim;
pub mod trig;
pub mod wire;
pub mod world;

pub use scenario::Scenario;
