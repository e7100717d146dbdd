//! The Unix-socket baseline: one stream per agent, views and commands as bincode [`frame`]s
//! copied through the kernel. [`host`] listens on the run's socket; [`agent`] connects to it.
pub mod agent;
pub mod frame;
pub mod host;
