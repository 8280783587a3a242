//! Installing new weights off the control loop.
//!
//! Payloads from the weights topic go to the installer thread as Zenoh delivered them,
//! over a channel: the network's thread never waits on a lock that this thread, at
//! the lowest scheduling priority, could hold while preempted. A large message is a
//! chain of fragments, and flattening it (a copy of all of it) is the installer's job,
//! not the receive thread's, which also carries the scans. The installer takes the
//! newest payload queued (the others are freed unread), flattens, decodes, checks and
//! builds the policy, then leaves it in a slot;
//! the control loop takes it from there between two decisions, a pointer move.
//! Superseded policies travel back to the installer to be freed, so the control loop
//! never frees a large allocation either.

use navrl_policy::{Arch, Bundle, Policy};
use navrl_proto::{decode, Dims, Weights};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::bytes::ZBytes;

#[derive(Default)]
struct Slots {
    ready: Option<Policy>,
    retired: Vec<Policy>,
}

/// The mailbox between the network, the installer thread and the control loop.
pub struct Installer {
    slots: Mutex<Slots>,
    incoming: Sender<ZBytes>,
    /// Only the installer thread receives.
    queue: Mutex<Receiver<ZBytes>>,
    /// Version of the newest policy built (the control loop may not have taken it yet).
    pub newest: AtomicU64,
    pub stop: AtomicBool,
    /// Atomics, not the shared counters' mutex: this thread runs at the lowest priority and,
    /// preempted while holding that lock, would keep the watchdog waiting on it.
    pub refused: AtomicU64,
    pub installed: AtomicU64,
    /// Architecture the robot accepts (any when None).
    arch: Option<Arch>,
    /// Whose signature weights must carry.
    trust: navrl_proto::Trust,
}

impl Installer {
    pub fn new(arch: Option<Arch>, trust: navrl_proto::Trust) -> Arc<Installer> {
        let (incoming, queue) = channel();
        Arc::new(Installer { slots: Mutex::default(), incoming, queue: Mutex::new(queue), newest: AtomicU64::new(0), stop: AtomicBool::new(false), refused: AtomicU64::new(0), installed: AtomicU64::new(0), arch, trust })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Slots> {
        self.slots.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A weights payload from the network (any thread; neither copies nor waits).
    pub fn offer(&self, bytes: impl Into<ZBytes>) {
        // Cannot fail: the receiving end lives in `self`.
        let _ = self.incoming.send(bytes.into());
    }

    /// A policy loaded from a file at start.
    pub fn install_now(&self, p: Policy) {
        self.newest.store(p.version, Ordering::Release);
        self.lock().ready = Some(p);
    }

    /// The control loop's side: a newly built policy, if any (O(1)).
    pub fn take(&self) -> Option<Policy> {
        self.slots.try_lock().ok().and_then(|mut s| s.ready.take())
    }

    /// Hands a superseded policy back to be freed on the installer's thread.
    pub fn retire(&self, p: Policy) {
        if let Ok(mut s) = self.slots.try_lock() {
            s.retired.push(p);
        }
    }

    fn refuse(&self, why: String) {
        tracing::warn!("robot: refused weights: {why}; keeping version {}", self.newest.load(Ordering::Acquire));
        self.refused.fetch_add(1, Ordering::Relaxed);
    }

    /// Decodes, checks and builds one payload.
    fn build(&self, bytes: &[u8]) {
        let w = match decode::<Weights>(bytes, &Dims { obs_dim: 0, act_dim: 0 }) {
            Ok(w) => w,
            Err(e) => return self.refuse(e.to_string()),
        };
        let current = self.newest.load(Ordering::Acquire);
        if w.version <= current {
            return;
        }
        if let Err(e) = self.trust.check(&w) {
            return self.refuse(format!("version {}: {e}", w.version));
        }
        let version = w.version;
        let b = Bundle::from_parts(w.meta, w.tensors.into_iter().map(|t| (t.name, t.shape.iter().map(|d| *d as usize).collect(), t.data.0)));
        match Policy::from_bundle(&b, self.arch.as_ref()) {
            Ok(p) if p.version == version => {
                tracing::info!("robot: policy version {version} ready");
                self.newest.store(version, Ordering::Release);
                self.installed.fetch_add(1, Ordering::Relaxed);
                let old = self.lock().ready.replace(p);
                drop(old);
            }
            Ok(p) => self.refuse(format!("message version {version} carries a policy stamped {}", p.version)),
            Err(e) => self.refuse(format!("version {version}: {e}")),
        }
    }

    /// The installer thread: runs until `stop`.
    pub fn run(self: Arc<Self>) {
        crate::sched::lower();
        let queue = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        while !self.stop.load(Ordering::Relaxed) {
            let newest = match queue.recv_timeout(Duration::from_millis(100)) {
                Ok(first) => Some(queue.try_iter().last().unwrap_or(first)),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return,
            };
            let retired = std::mem::take(&mut self.lock().retired);
            drop(retired);
            if let (Some(b), false) = (newest, self.stop.load(Ordering::Relaxed)) {
                self.build(&b.to_bytes());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navrl_policy::Ddpg;
    use navrl_proto::{encode, NamedTensor, F32s};

    fn weights(version: u64, poison: bool) -> Vec<u8> {
        let arch = Arch { hidden: 8, latent: 4, ..Arch::default() };
        let b = Ddpg::<f32>::new(arch, Default::default(), 1).export_policy(version);
        let mut tensors: Vec<NamedTensor> = b.tensors.iter().map(|t| NamedTensor { name: t.name.clone(), shape: t.shape.iter().map(|d| *d as u32).collect(), data: F32s(t.data.clone()) }).collect();
        if poison {
            tensors[0].data.0[0] = f32::NAN;
        }
        encode(&Weights { run: "r".into(), version, meta: b.meta.iter().map(|(k, v)| (k.clone(), v.clone())).collect(), tensors, signature: vec![] })
    }

    #[test]
    fn newest_valid_version_wins() {
        let inst = Installer::new(None, navrl_proto::Trust::Anyone);
        inst.build(&weights(3, false));
        assert_eq!(inst.take().unwrap().version, 3);
        assert!(inst.take().is_none(), "taken once");
        inst.build(&weights(2, false));
        assert!(inst.take().is_none(), "older versions are ignored");
        inst.build(&weights(5, true));
        inst.build(b"garbage");
        assert!(inst.take().is_none());
        assert_eq!(inst.refused.load(Ordering::Relaxed), 2);
        assert_eq!(inst.newest.load(Ordering::Acquire), 3, "a refused version keeps the current one");
        inst.build(&weights(6, false));
        assert_eq!(inst.take().unwrap().version, 6);
    }

    #[test]
    fn offer_waits_on_nothing_the_installer_holds_and_the_newest_queued_wins() {
        let inst = Installer::new(None, navrl_proto::Trust::Anyone);
        {
            // The installer thread preempted inside its lock: the network still delivers.
            let _held = inst.lock();
            inst.offer(weights(3, false));
            inst.offer(weights(4, false));
            inst.offer(b"garbage".to_vec());
            inst.offer(weights(5, false));
        }
        let t = std::thread::spawn({
            let inst = inst.clone();
            move || inst.run()
        });
        let t0 = std::time::Instant::now();
        while inst.newest.load(Ordering::Acquire) != 5 {
            assert!(t0.elapsed() < Duration::from_secs(10), "version 5 never installed");
            std::thread::sleep(Duration::from_millis(5));
        }
        inst.stop.store(true, Ordering::Relaxed);
        t.join().unwrap();
        assert_eq!(inst.take().unwrap().version, 5);
        assert_eq!(inst.installed.load(Ordering::Relaxed), 1, "the payloads behind the newest are not built");
        assert_eq!(inst.refused.load(Ordering::Relaxed), 0, "nor decoded");
    }
}
