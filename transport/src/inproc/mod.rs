//! The in-process transport: agents are threads of the host process; views and commands move as
//! recycled boxes through crossbeam channels. [`host`] starts the threads (running the agent loop
//! it is handed) and [`agent`] is the link each of them serves over.
pub mod agent;
pub mod host;
