//! The pigeon controller (MODEL.md §§2–4, 6): a pure function of one UAV's [`View`] returning a
//! [`Command`]. Each equation lives in one named function in [`forces`], [`mode`],
//! [`temp_target`] or [`command`], with a test against its closed form next to it.
//!
//! [`View`]: crate::wire::View
//! [`Command`]: crate::wire::Command
pub mod command;
pub mod controller;
pub mod forces;
pub mod mode;
pub mod temp_target;

pub use controller::control;
