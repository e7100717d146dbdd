//! The pigeon controller (MODEL.md §§2–4, 6): a pure function of one UAV's [`View`] returning a
//! [`Command`]. Each equation lives in one named function in [`forces`], [`mode`],
//! [`temp_target`] or [`command`], with a test against its closed form next to it. [`olfati`] is
//! the Olfati-Saber (2006) flocking baseline over the same view and command.
//!
//! [`View`]: crate::wire::View
//! [`Command`]: crate::wire::Command
pub mod command;
pub mod controller;
pub mod forces;
pub mod mode;
pub mod olfati;
pub mod temp_target;

pub use controller::{control, control_own};
