//! `columba-model`: the pigeon controller of docs/model.md §§2–4 and 6 as a pure function of one
//! UAV's [`View`](wire::View) returning a [`Command`](wire::Command), with what it is built on.
//!
//! - [`wire`]: the `#[repr(C)]` view and command payloads (iceoryx2's `ZeroCopySend` behind the
//!   `iceoryx2` feature, which only the transport crate enables).
//! - [`math`], [`trig`], [`geometry`]: vectors, the bit-exact sine, cosine and arc tangent, and
//!   the obstacles' surface distances.
//! - The controller: each equation in one named function in [`forces`], [`mode`],
//!   [`temp_target`] or [`command`], with a test against its closed form next to it;
//!   [`controller`] puts them together; [`olfati`] is the Olfati-Saber (2006) flocking baseline
//!   over the same view and command.
pub mod batch;
pub mod command;
pub mod controller;
pub mod forces;
pub mod geometry;
pub mod info;
pub mod layout;
pub mod math;
pub mod mode;
pub mod olfati;
pub mod safety;
pub mod temp_target;
pub mod trig;
pub mod wire;

pub use controller::{control, control_own};
