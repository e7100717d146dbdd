//! The iceoryx2 transport: per UAV a `view` (host → agent) and a `cmd` (agent → host)
//! publish-subscribe service, per agent a `wake` and a `done` event service (`docs/wire.md`).
//! [`host`] creates them, with limits sized for the run; [`agent`] only opens its own. [`wake`]
//! holds the two ways a tick's wake-ups travel (events, the tick gate), each with both sides.
pub mod agent;
pub mod host;
pub mod info;
pub mod wake;
