//! Thread scheduling: the watchdog and the control loop ahead of everything else on
//! the robot's computer, the installer behind it.
//!
//! On a loaded computer a thread woken from sleep waits for a core behind the threads
//! already running (Zenoh's receive and send threads while a large weights message
//! arrives, the installer decoding it). `SCHED_FIFO` puts the watchdog's timer and the
//! control loop first, as ros2_control does for its loop; both sleep almost all of
//! the time, so they cannot starve the rest. It needs `CAP_SYS_NICE` (or an
//! `rtprio` limit); without it the thread keeps the normal policy and a warning says so.

/// Puts this thread under `SCHED_FIFO` at `priority` (1-99). Err names why not.
pub fn realtime(priority: u8) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        let p = libc::sched_param { sched_priority: priority.clamp(1, 99) as i32 };
        // SAFETY: sets this thread's own policy; a refusal changes nothing.
        let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::from_raw_os_error(rc).to_string())
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = priority;
        Err("real-time scheduling is only set on Linux".into())
    }
}

/// Sets `SCHED_FIFO` when asked (`priority` > 0), warning with the reason when refused.
pub fn realtime_or_warn(what: &str, priority: u8) {
    if priority == 0 {
        return;
    }
    match realtime(priority) {
        Ok(()) => tracing::info!("robot: {what} thread at SCHED_FIFO priority {priority}"),
        Err(e) => tracing::warn!("robot: {what} thread keeps the normal scheduler: SCHED_FIFO {priority} refused ({e}); grant CAP_SYS_NICE or an rtprio limit, or set robot.realtime_priority = 0"),
    }
}

/// This thread runs on what the other threads leave: `SCHED_IDLE`, which any other
/// thread preempts on waking (nice +19 where the kernel refuses it). It is not starved:
/// on cores kept busy it still gets a small share (weight 3 against nice 0's 1,024), so
/// weights install on a saturated computer too, only later.
pub fn lower() {
    #[cfg(target_os = "linux")]
    // SAFETY: scheduling calls on this thread's own id; failure leaves it as it was.
    unsafe {
        let p = libc::sched_param { sched_priority: 0 };
        if libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_IDLE, &p) != 0 {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            let _ = libc::setpriority(libc::PRIO_PROCESS, tid, 19);
        }
    }
}

/// The machine's (steal, total) CPU ticks from /proc/stat: on a virtual machine, time
/// the host ran something else while this one wanted its cores, which no code here
/// can win back. `navrl bench robot` and the timing tests report it.
pub fn cpu_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat.lines().next()?.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
    Some((*v.get(7)?, v.iter().take(8).sum()))
}
