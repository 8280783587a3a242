//! Pieces every role command shares: sessions, signals, ports, overrides.

use anyhow::Context;
use navrl_proto::NetConfig;
use std::time::Duration;

/// Opens a Zenoh session; the error names the endpoints.
pub async fn open_session(net: &NetConfig) -> anyhow::Result<zenoh::Session> {
    let cfg = net.clone().with_env()?.to_zenoh()?;
    zenoh::open(cfg).await.map_err(|e| anyhow::anyhow!("opening a zenoh session (listen {:?}, connect {:?}): {e}", net.listen, net.connect))
}

/// Closes a session, bounded: Zenoh's close has been seen to block behind Docker networking.
pub async fn close_session(s: zenoh::Session) {
    let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("installing a SIGTERM handler");
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// A TCP port free on loopback right now.
pub fn free_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(l.local_addr()?.port())
}

/// The multi-thread runtime every command uses (Zenoh needs multi-thread; two
/// workers suffice: the heavy loops run on their own threads).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")
}

/// Milliseconds since the epoch: a worker's epoch, strictly increasing across restarts.
pub fn now_epoch() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}
