//! The live view (`--live [ADDR]`): a Foxglove WebSocket server on the recorder's channels, so
//! Foxglove connected to `ws://ADDR` shows the swarm while it flies. Each client has its own
//! bounded queue that drops its oldest messages when the client is slow: the run never waits
//! for a viewer. The channels sent once or only on change (the scenario, the obstacles, the UAV
//! entities, the summaries) are latched: a client that subscribes later gets the last one.
use super::RecordError;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelId, Context, PartialMetadata, RawChannel, WebSocketServerHandle};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

/// Where `--live` listens when given no address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// A latched channel's last message and its log time.
type Last = (Arc<RawChannel>, Vec<u8>, u64);

/// The last message of each latched channel.
#[derive(Default)]
pub struct Latched {
    last: Mutex<HashMap<ChannelId, Last>>,
}

impl Latched {
    /// Keeps `msg` (logged at `log_time`) as `ch`'s last message.
    pub fn keep(&self, ch: &Arc<RawChannel>, msg: &[u8], log_time: u64) {
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        match last.get_mut(&ch.id()) {
            Some(e) => {
                e.1.clear();
                e.1.extend_from_slice(msg);
                e.2 = log_time;
            }
            None => {
                last.insert(ch.id(), (ch.clone(), msg.to_vec(), log_time));
            }
        }
    }
}

impl ServerListener for Latched {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((ch, msg, t)) = last.get(&channel.id()) {
            ch.log_with_meta_to_sink(msg, PartialMetadata::with_log_time(*t), client.sink_id());
        }
    }
}

/// A running live server.
pub struct Live {
    handle: Option<WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    pub latched: Arc<Latched>,
    pub addr: SocketAddr,
}

impl Live {
    /// Serves the channels of `ctx` on `addr` (port 0: any free port, see [`Live::addr`]).
    pub fn start(ctx: &Arc<Context>, addr: SocketAddr, name: &str) -> Result<Live, RecordError> {
        let what = || format!("--live {addr}");
        // One worker thread of its own: the server's work never competes with more than one core.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("columba-live")
            .enable_all()
            .build()
            .map_err(|source| RecordError::Io { path: what(), source })?;
        let latched = Arc::new(Latched::default());
        let handle = ctx
            .websocket_server()
            .name(name)
            .bind(addr.ip().to_string(), addr.port())
            .listener(latched.clone())
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|source| RecordError::Foxglove { what: what(), source })?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        Ok(Live { handle: Some(handle), runtime: Some(runtime), latched, addr })
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// Stops the server and its thread (clients are disconnected).
    pub fn stop(&mut self) {
        if let Some(h) = self.handle.take() {
            let done = h.stop();
            if let Some(rt) = &self.runtime {
                let _guard = rt.enter();
                rt.block_on(async {
                    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), done.wait()).await;
                });
            }
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(std::time::Duration::from_secs(1));
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.stop();
    }
}
