//! The machine floor: a raw iceoryx2 publish-subscribe ping-pong between two processes (no
//! runtime, a 64-byte payload), and a pipe ping-pong between two threads pinned to the same core
//! or to different cores. One-way latency = round trip / 2.
use anyhow::{Context, Result, anyhow};
use columba_host::placement::HostPin;
use columba_os::mono_ns;
use columba_transport::ipc::{RunSpace, Svc};
use iceoryx2::prelude::*;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("columba.bench.Ping.v1")]
pub struct Ping {
    pub seq: u64,
    pub stamp: u64,
    pub pad: [u64; 6],
}

/// One-way latency figures (µs).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct OneWay {
    pub round_trips: usize,
    pub p50_us: f64,
    pub p99_us: f64,
}

fn one_way(mut rtt_ns: Vec<u64>) -> OneWay {
    rtt_ns.sort_unstable();
    let q = |p: f64| rtt_ns[((rtt_ns.len() - 1) as f64 * p).round() as usize] as f64 / 2000.0;
    OneWay { round_trips: rtt_ns.len(), p50_us: q(0.5), p99_us: q(0.99) }
}

type PingService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, Ping, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// `spin` = busy poll with a yield per poll; otherwise block in a WaitSet.
fn services(
    node: &Node<Svc>,
    space: &RunSpace,
    create: bool,
) -> Result<(PingService, PingService, EventService, EventService)> {
    let n = |s: &str| ServiceName::new(&format!("columba/{}/bench/{s}", space.run_id)).map_err(|e| anyhow!("{e:?}"));
    let ps = |s: &str| -> Result<_> {
        let b = node.service_builder(&n(s)?).publish_subscribe::<Ping>();
        Ok(if create {
            b.max_publishers(1)
                .max_subscribers(1)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .enable_safe_overflow(true)
                .create()
                .map_err(|e| anyhow!("{e:?}"))?
        } else {
            open_retry(|| b.clone().open())?
        })
    };
    let ev = |s: &str| -> Result<_> {
        let b = node.service_builder(&n(s)?).event();
        Ok(if create { b.create().map_err(|e| anyhow!("{e:?}"))? } else { open_retry(|| b.clone().open())? })
    };
    Ok((ps("ping")?, ps("pong")?, ev("ping-ev")?, ev("pong-ev")?))
}

fn open_retry<T, E: std::fmt::Debug>(mut f: impl FnMut() -> Result<T, E>) -> Result<T> {
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if Instant::now() > until => return Err(anyhow!("{e:?}")),
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

fn node(space: &RunSpace, name: &str) -> Result<Node<Svc>> {
    NodeBuilder::new()
        .name(&NodeName::new(name)?)
        .config(&space.config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| anyhow!("{e:?}"))
}

/// Receives one sample from `sub`, spinning or blocking on `listener`.
fn recv(
    sub: &iceoryx2::port::subscriber::Subscriber<Svc, Ping, ()>,
    listener: &iceoryx2::port::listener::Listener<Svc>,
    spin: bool,
) -> Result<Ping> {
    loop {
        if let Some(s) = sub.receive().map_err(|e| anyhow!("{e:?}"))? {
            return Ok(*s.payload());
        }
        if spin {
            std::thread::yield_now();
        } else {
            listener.timed_wait(|_| {}, Duration::from_secs(5)).map_err(|e| anyhow!("{e:?}"))?;
        }
    }
}

fn send(p: &iceoryx2::port::publisher::Publisher<Svc, Ping, ()>, v: Ping) -> Result<()> {
    p.loan_uninit().map_err(|e| anyhow!("{e:?}"))?.write_payload(v).send().map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

/// The peer process (`columba bench peer`): echoes every ping until seq = u64::MAX.
pub fn peer(run_id: &str, spin: bool) -> Result<()> {
    let space = RunSpace::new(run_id).map_err(|e| anyhow!(e))?;
    let node = node(&space, "bench-peer")?;
    let (ping, pong, ping_ev, pong_ev) = services(&node, &space, false)?;
    let sub = ping.subscriber_builder().create().map_err(|e| anyhow!("{e:?}"))?;
    let publ = pong.publisher_builder().create().map_err(|e| anyhow!("{e:?}"))?;
    let listener = ping_ev.listener_builder().create().map_err(|e| anyhow!("{e:?}"))?;
    let notifier = pong_ev.notifier_builder().create().map_err(|e| anyhow!("{e:?}"))?;
    send(&publ, Ping { seq: u64::MAX - 1, stamp: 0, pad: [0; 6] })?;
    notifier.notify().map_err(|e| anyhow!("{e:?}"))?;
    loop {
        let m = recv(&sub, &listener, spin)?;
        if m.seq == u64::MAX {
            return Ok(());
        }
        send(&publ, m)?;
        if !spin {
            notifier.notify().map_err(|e| anyhow!("{e:?}"))?;
        }
    }
}

/// The Zenoh peer process (`columba bench peer --zenoh ENDPOINT`): a client session that puts
/// every ping it receives back as a pong, from Zenoh's callback, until seq = u64::MAX.
pub fn zenoh_peer(run_id: &str, endpoint: &str) -> Result<()> {
    use zenoh::Wait;
    let opts = columba_transport::zenoh::ZenohOpts { endpoint: endpoint.into(), config_file: None };
    let s = zenoh::open(opts.config(false)?).wait().map_err(|e| anyhow!("{e}"))?;
    let pong = zenoh_publisher(&s, &format!("columba/{run_id}/bench/pong"))?;
    let (tx, rx) = crossbeam::channel::bounded::<()>(1);
    let _sub = s
        .declare_subscriber(format!("columba/{run_id}/bench/ping"))
        .callback(move |m| {
            let b = m.payload().to_bytes();
            if b.len() >= 8 && u64::from_le_bytes(b[..8].try_into().expect("8 bytes")) == u64::MAX {
                let _ = tx.try_send(());
            } else {
                let _ = pong.put(b.into_owned()).wait();
            }
        })
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let hello = zenoh_publisher(&s, &format!("columba/{run_id}/bench/pong"))?;
    hello.put((u64::MAX - 1).to_le_bytes().repeat(8)).wait().map_err(|e| anyhow!("{e}"))?;
    rx.recv_timeout(Duration::from_secs(600)).map_err(|_| anyhow!("no end of the ping-pong"))?;
    Ok(())
}

fn zenoh_publisher(s: &zenoh::Session, key: &str) -> Result<zenoh::pubsub::Publisher<'static>> {
    use zenoh::Wait;
    use zenoh::qos::{CongestionControl, Priority};
    s.declare_publisher(key.to_string())
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(|e| anyhow!("{e}"))
}

/// Raw Zenoh ping-pong over TCP (loopback, or where `net` says) with a peer process, blocking:
/// this process's router session puts a 64-byte ping as the runtime's host does, the peer's
/// client session puts it back from its callback; stops early as [`iceoryx2_pingpong_until`]
/// does.
pub fn zenoh_pingpong_until(
    exe: &std::path::Path,
    round_trips: usize,
    stop: &AtomicBool,
    budget: Option<Duration>,
    net: &crate::sweep::ZenohNet,
) -> Result<OneWay> {
    use zenoh::Wait;
    let until = budget.map(|b| Instant::now() + b);
    let run = RunSpace::generate().run_id;
    let endpoint = net.endpoint()?;
    let opts = columba_transport::zenoh::ZenohOpts { endpoint: endpoint.clone(), config_file: None };
    let s = zenoh::open(opts.config(true)?).wait().map_err(|e| anyhow!("{e}"))?;
    let ping = zenoh_publisher(&s, &format!("columba/{run}/bench/ping"))?;
    let (tx, rx) = crossbeam::channel::unbounded::<u64>();
    let _sub = s
        .declare_subscriber(format!("columba/{run}/bench/pong"))
        .callback(move |m| {
            let b = m.payload().to_bytes();
            if b.len() >= 8 {
                let _ = tx.send(u64::from_le_bytes(b[..8].try_into().expect("8 bytes")));
            }
        })
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let mut child = net
        .command(exe)
        .args(["bench", "peer", "--run", &run, "--zenoh", &endpoint])
        .spawn()
        .context("spawning the Zenoh ping-pong peer")?;
    let result = (|| {
        let next = || rx.recv_timeout(Duration::from_secs(10)).map_err(|_| anyhow!("no pong in 10 s"));
        anyhow::ensure!(next()? == u64::MAX - 1, "unexpected hello");
        let mut rtt = Vec::with_capacity(round_trips);
        let warmup = round_trips / 10;
        for seq in 0..(round_trips + warmup) as u64 {
            anyhow::ensure!(!stop.load(Ordering::Relaxed), "interrupted");
            if until.is_some_and(|u| Instant::now() >= u) && rtt.len() >= 100 {
                break;
            }
            let t0 = mono_ns();
            let mut msg = [0u8; 64];
            msg[..8].copy_from_slice(&seq.to_le_bytes());
            ping.put(msg.to_vec()).wait().map_err(|e| anyhow!("{e}"))?;
            anyhow::ensure!(next()? == seq, "out of order pong");
            if seq as usize >= warmup {
                rtt.push(mono_ns() - t0);
            }
        }
        Ok(one_way(rtt))
    })();
    let _ = ping.put(u64::MAX.to_le_bytes().repeat(8)).wait();
    let _ = child.wait();
    result
}

/// Raw iceoryx2 ping-pong with a peer process; `cpus` pins (host, peer) when given.
pub fn iceoryx2_pingpong(
    exe: &std::path::Path,
    spin: bool,
    round_trips: usize,
    cpus: Option<(usize, usize)>,
) -> Result<OneWay> {
    iceoryx2_pingpong_until(exe, spin, round_trips, cpus, &AtomicBool::new(false), None)
}

/// As [`iceoryx2_pingpong`], stopping early (with an error) when `stop` is set, and after
/// `budget` of wall time (with the round trips made: `OneWay::round_trips` says how many); the
/// peer exits and the files go either way.
pub fn iceoryx2_pingpong_until(
    exe: &std::path::Path,
    spin: bool,
    round_trips: usize,
    cpus: Option<(usize, usize)>,
    stop: &AtomicBool,
    budget: Option<Duration>,
) -> Result<OneWay> {
    let until = budget.map(|b| Instant::now() + b);
    let space = RunSpace::generate();
    let result = (|| {
        let node = node(&space, "bench-host")?;
        let (ping, pong, ping_ev, pong_ev) = services(&node, &space, true)?;
        let publ = ping.publisher_builder().create().map_err(|e| anyhow!("{e:?}"))?;
        let sub = pong.subscriber_builder().create().map_err(|e| anyhow!("{e:?}"))?;
        let notifier = ping_ev.notifier_builder().create().map_err(|e| anyhow!("{e:?}"))?;
        let listener = pong_ev.listener_builder().create().map_err(|e| anyhow!("{e:?}"))?;
        let mut cmd = std::process::Command::new(exe);
        cmd.args(["bench", "peer", "--run", &space.run_id]);
        if spin {
            cmd.arg("--spin");
        }
        let placement = cpus.map(|c| columba_os::cpu::Placement::core(c.1));
        columba_os::ChildSetup { own_group: false, placement, keep_fd: None }.install(&mut cmd);
        let mut child = cmd.spawn().context("spawning the ping-pong peer")?;
        let _pin = cpus.and_then(|(h, _)| HostPin::pin(h).ok());
        let hello = recv(&sub, &listener, false)?;
        anyhow::ensure!(hello.seq == u64::MAX - 1, "unexpected hello");
        let mut rtt = Vec::with_capacity(round_trips);
        let warmup = round_trips / 10;
        let mut interrupted = false;
        for seq in 0..(round_trips + warmup) as u64 {
            if stop.load(Ordering::Relaxed) {
                interrupted = true;
                break;
            }
            if until.is_some_and(|u| Instant::now() >= u) && rtt.len() >= 100 {
                break;
            }
            let t0 = mono_ns();
            send(&publ, Ping { seq, stamp: t0, pad: [0; 6] })?;
            if !spin {
                notifier.notify().map_err(|e| anyhow!("{e:?}"))?;
            }
            let m = recv(&sub, &listener, spin)?;
            anyhow::ensure!(m.seq == seq, "out of order pong");
            if seq as usize >= warmup {
                rtt.push(mono_ns() - t0);
            }
        }
        send(&publ, Ping { seq: u64::MAX, stamp: 0, pad: [0; 6] })?;
        notifier.notify().map_err(|e| anyhow!("{e:?}"))?;
        let _ = child.wait();
        anyhow::ensure!(!interrupted, "interrupted");
        Ok(one_way(rtt))
    })();
    space.remove_files();
    result
}

/// Pins the calling thread to one CPU (best effort).
pub fn pin_current(cpu: usize) {
    let _ = columba_os::cpu::pin_self(&[cpu]);
}

/// The two cores the cross-core floors use: the first two this process may run on (the first
/// twice when it may use only one).
pub fn floor_cores() -> (usize, usize) {
    let cpus = columba_host::placement::allowed_cpus();
    let first = cpus.first().copied().unwrap_or(0);
    (first, cpus.get(1).copied().unwrap_or(first))
}

/// Pipe ping-pong of one byte between two threads pinned to `cpus`.
pub fn pipe_pingpong(round_trips: usize, cpus: (usize, usize)) -> Result<OneWay> {
    pipe_pingpong_until(round_trips, cpus, &AtomicBool::new(false), None)
}

/// As [`pipe_pingpong`], stopping early (with an error) when `stop` is set, and after `budget`
/// of wall time (with the round trips made).
pub fn pipe_pingpong_until(
    round_trips: usize,
    cpus: (usize, usize),
    stop: &AtomicBool,
    budget: Option<Duration>,
) -> Result<OneWay> {
    let until = budget.map(|b| Instant::now() + b);
    let mut a = [0i32; 2];
    let mut b = [0i32; 2];
    // SAFETY: pipe(2) into arrays we own.
    unsafe {
        anyhow::ensure!(libc::pipe(a.as_mut_ptr()) == 0 && libc::pipe(b.as_mut_ptr()) == 0, "pipe failed");
    }
    let (a_r, a_w, b_r, b_w) = (a[0], a[1], b[0], b[1]);
    let total = round_trips + round_trips / 10;
    let echo = std::thread::spawn(move || {
        pin_current(cpus.1);
        let mut byte = [0u8; 1];
        for _ in 0..total {
            // SAFETY: reads/writes of one byte on our pipe ends.
            unsafe {
                if libc::read(a_r, byte.as_mut_ptr().cast(), 1) != 1 {
                    return;
                }
                libc::write(b_w, byte.as_ptr().cast(), 1);
            }
        }
    });
    let pin = HostPin::pin(cpus.0).ok();
    let mut rtt = Vec::with_capacity(round_trips);
    let mut byte = [7u8; 1];
    let (mut interrupted, mut closed) = (false, false);
    for k in 0..total {
        let over = until.is_some_and(|u| Instant::now() >= u) && rtt.len() >= 100;
        if stop.load(Ordering::Relaxed) || over {
            interrupted = !over;
            closed = true;
            // The echo thread reads end of file and returns.
            // SAFETY: closing our write end once; it is not closed again below.
            unsafe { libc::close(a_w) };
            break;
        }
        let t0 = mono_ns();
        // SAFETY: as above.
        unsafe {
            libc::write(a_w, byte.as_ptr().cast(), 1);
            libc::read(b_r, byte.as_mut_ptr().cast(), 1);
        }
        if k >= round_trips / 10 {
            rtt.push(mono_ns() - t0);
        }
    }
    drop(pin);
    let _ = echo.join();
    // SAFETY: closing the fds we opened.
    unsafe {
        for fd in [a_r, b_r, b_w] {
            libc::close(fd);
        }
        if !closed {
            libc::close(a_w);
        }
    }
    anyhow::ensure!(!interrupted, "interrupted");
    Ok(one_way(rtt))
}
