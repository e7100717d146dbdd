//! Benchmarks that print figures (never timed tests). Inputs are generated from seeds outside
//! the timed region.
pub mod fanout;
pub mod pingpong;
pub mod record;
pub mod runtime;
pub mod scaled;
pub mod sim_speed;
pub mod soak;
pub mod sweep;
