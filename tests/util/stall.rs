//! The machine's own stalls, measured beside a timing test.
//!
//! On a shared virtual machine the host can take a vCPU away for tens of
//! milliseconds (steal). No thread on the guest, real-time or not, runs meanwhile, so
//! a deadline of one control period cannot be met across such a pause by any code. A
//! bare timer per CPU (the watchdog's own `Ticker`, at 2 ms ticks), pinned there at
//! the watchdog's scheduling, records how late it woke: a timing test reads its
//! figure against the pauses this probe saw in the same window, and prints both.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use navrl_inference::watchdog::Ticker;
use navrl_inference::{sched, RobotConfig};

/// Wake-ups later than this are kept (the scheduler's ordinary jitter is not).
const KEEP: Duration = Duration::from_millis(2);

pub struct StallProbe {
    stop: Arc<AtomicBool>,
    /// (when the timer woke, how late), every CPU's.
    late: Arc<Mutex<Vec<(Instant, Duration)>>>,
    threads: Vec<JoinHandle<()>>,
    steal0: Option<(u64, u64)>,
    realtime: bool,
}

impl StallProbe {
    /// One timer per CPU this process may use, at `SCHED_FIFO` `priority` where allowed.
    pub fn start(priority: u8) -> StallProbe {
        let stop = Arc::new(AtomicBool::new(false));
        let late: Arc<Mutex<Vec<(Instant, Duration)>>> = Default::default();
        let rt = Arc::new(AtomicBool::new(true));
        let threads = cpus()
            .into_iter()
            .map(|cpu| {
                let (stop, late, rt) = (stop.clone(), late.clone(), rt.clone());
                std::thread::spawn(move || {
                    if !(pin(cpu) && sched::realtime(priority).is_ok()) {
                        rt.store(false, Ordering::Relaxed);
                    }
                    let mut ticker = Ticker::new(&probe_cfg());
                    while !stop.load(Ordering::Relaxed) {
                        let l = ticker.wait();
                        if l > KEEP {
                            late.lock().unwrap().push((Instant::now(), l));
                        }
                    }
                })
            })
            .collect();
        std::thread::sleep(probe_cfg().period() / 2);
        let realtime = rt.load(Ordering::Relaxed);
        StallProbe { stop, late, threads, steal0: sched::cpu_ticks(), realtime }
    }

    /// The longest pause that overlapped `[from, to]`, on any CPU.
    pub fn max_in(&self, from: Instant, to: Instant) -> Duration {
        self.late.lock().unwrap().iter().filter(|(woke, l)| *woke >= from && woke.checked_sub(*l).is_none_or(|began| began <= to)).map(|e| e.1).max().unwrap_or_default()
    }

    /// The longest pause since the start.
    pub fn max(&self) -> Duration {
        self.late.lock().unwrap().iter().map(|e| e.1).max().unwrap_or_default()
    }

    /// What it saw, for the test's output.
    pub fn describe(&self) -> String {
        let max = self.max();
        let late = self.late.lock().unwrap();
        let over = |ms: u64| late.iter().filter(|e| e.1 > Duration::from_millis(ms)).count();
        let steal = self.steal0.zip(sched::cpu_ticks()).map(|((s0, t0), (s1, t1))| format!("{:.2} %", 100.0 * (s1 - s0) as f64 / (t1 - t0).max(1) as f64)).unwrap_or_else(|| "unknown".into());
        format!(
            "the machine's own timer ({} per CPU, 2 ms ticks): longest pause over 2 ms {:.1} ms (0: none), {} over 10 ms, {} over 40 ms; steal {steal}",
            if self.realtime { "SCHED_FIFO" } else { "normal scheduling" },
            max.as_secs_f64() * 1e3,
            over(10),
            over(40)
        )
    }
}

impl Drop for StallProbe {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// The CPUs this process may run on.
fn cpus() -> Vec<usize> {
    // SAFETY: reads this process's affinity mask into a zeroed set.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return vec![0];
        }
        (0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect()
    }
}

/// Pins this thread to `cpu`; false when refused.
fn pin(cpu: usize) -> bool {
    // SAFETY: sets this thread's own affinity; a refusal changes nothing.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// The watchdog's timer at a 10 ms period: 2 ms ticks, finer than the watchdog's
/// 10 ms, so that a pause is timed closely.
fn probe_cfg() -> RobotConfig {
    RobotConfig { control_period: 0.01, ..Default::default() }
}
